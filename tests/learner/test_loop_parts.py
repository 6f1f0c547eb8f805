"""The learner loop's parts on their own, on a fake clock: the run's wall time and its resume, the
checkpoint writer's timer and its policy for writes that fail, the heartbeat's and metrics' timers, the
evaluations' schedule, and the end of the run, which writes summary.json once and names what it could
not write."""
from __future__ import annotations

import errno
import json

import numpy as np
import pytest
import torch

from tests.helpers import ACROBOT, FakeClock, small_config
from zenrl.actors.envs import SOLVE_WINDOW
from zenrl.algos import get_algorithm
from zenrl.learner import checkpoint_writer
from zenrl.learner.best import BestPolicy
from zenrl.learner.checkpoint_writer import CheckpointWriter
from zenrl.learner.checkpoints import checkpoint_state, restore
from zenrl.learner.end_of_run import EndOfRun
from zenrl.learner.evaluations import PeriodicEvaluations
from zenrl.learner.learner import HEARTBEAT_S, JOIN_RESEND_S, METRICS_S, Timers
from zenrl.learner.run_files import FailedWrites, RunFilesNotWritten
from zenrl.learner.stats import RunStats
from zenrl.learner.visited import VisitedStates

FULL = OSError(errno.ENOSPC, "No space left on device")


class Log:
    """A MetricsLog's flush and close: None (every row written) or the error it is told to give."""

    def __init__(self):
        self.error: OSError | None = None

    def flush(self) -> OSError | None:
        return self.error

    close = flush


class Disk:
    """checkpoint.pt's and visited.npz's writes, each failing while its name is in ``full``."""

    def __init__(self, monkeypatch, visited: VisitedStates):
        self.full: set[str] = set()
        self.written: list[str] = []
        real_save, real_visited = checkpoint_writer.save_checkpoint, visited.save

        def save_checkpoint(path, state):
            self.write(path, lambda: real_save(path, state))

        monkeypatch.setattr(checkpoint_writer, "save_checkpoint", save_checkpoint)
        monkeypatch.setattr(visited, "save", lambda path: self.write(path, lambda: real_visited(path)))

    def write(self, path, write) -> None:
        if path.name in self.full:
            raise FULL
        write()
        self.written.append(path.name)


def test_the_runs_wall_time_and_its_solve_count_on_the_loops_clock_and_a_resume_carries_them_on(tmp_path):
    cfg = small_config(tmp_path)
    torch.manual_seed(0)
    updater = get_algorithm("ppo").make_updater(cfg, ACROBOT)
    clock = FakeClock()
    stats = RunStats(-100.0, clock)
    clock.advance(2.5)
    assert stats.wall_s == 2.5 and stats.row("update", {})["wall_s"] == 2.5
    stats.env_steps = 10_000
    stats.add_episodes(np.full(SOLVE_WINDOW, -80.0, np.float32), np.full(SOLVE_WINDOW, 81), lambda row: None)
    assert stats.solved_wall_s == 2.5
    checkpoint = checkpoint_state(cfg, updater, stats)
    assert checkpoint["wall_s"] == 2.5

    later = FakeClock(start=50_000.0)  # a resume, in another process: its clock counts from elsewhere
    resumed = RunStats(-100.0, later)
    restore(checkpoint, cfg, updater, resumed, VisitedStates(16, ACROBOT.obs_dim, seed=0), tmp_path)
    assert resumed.wall_s == 2.5 and resumed.solved_wall_s == 2.5
    later.advance(1.0)
    assert resumed.wall_s == 3.5


def writer(tmp_path, monkeypatch, checkpoint_every=10):
    cfg = small_config(tmp_path, checkpoint_every=checkpoint_every)
    torch.manual_seed(0)
    updater = get_algorithm("ppo").make_updater(cfg, ACROBOT)
    stats, visited, log, said = RunStats(None), VisitedStates(16, ACROBOT.obs_dim, seed=0), Log(), []
    clock = FakeClock()
    disk = Disk(monkeypatch, visited)
    failures = FailedWrites(tmp_path, say=said.append)
    return CheckpointWriter(cfg, tmp_path, updater, stats, visited, log, failures, clock), clock, log, disk, said


def test_a_checkpoint_is_due_every_interval_on_the_clock_from_the_last_one(tmp_path, monkeypatch):
    checkpoints, clock, _, disk, _ = writer(tmp_path, monkeypatch, checkpoint_every=10)
    assert not checkpoints.due(clock())
    clock.advance(9.5)
    assert not checkpoints.due(clock())
    clock.advance(0.5)
    assert checkpoints.due(clock())
    assert checkpoints.save() and sorted(disk.written) == ["checkpoint.pt", "visited.npz"]
    assert not checkpoints.due(clock())  # counted from the save
    clock.advance(10)
    assert checkpoints.due(clock())


def test_without_an_interval_no_checkpoint_is_ever_due(tmp_path, monkeypatch):
    checkpoints, clock, _, _, _ = writer(tmp_path, monkeypatch, checkpoint_every=0)
    clock.advance(1e9)
    assert not checkpoints.due(clock())


def test_a_failed_checkpoint_write_is_said_once_and_tried_again_at_each_checkpoint(tmp_path, monkeypatch):
    checkpoints, clock, _, disk, said = writer(tmp_path, monkeypatch)
    disk.full = {"checkpoint.pt"}
    assert not checkpoints.save() and not checkpoints.save()
    assert disk.written == ["visited.npz", "visited.npz"]  # the other file is written each time
    assert len(said) == 1 and "cannot write checkpoint.pt" in said[0] and "No space left" in said[0]
    assert "tries again at the next checkpoint" in said[0] and checkpoints.written_env_steps is None
    disk.full = set()
    checkpoints.stats.env_steps = 64
    assert checkpoints.save()
    assert said[1:] == [f"zenrl: checkpoint.pt in {tmp_path} is written again"]
    assert checkpoints.written_env_steps == 64 and (tmp_path / "checkpoint.pt").exists()


def test_while_metrics_rows_cannot_be_written_the_checkpoint_waits_for_them(tmp_path, monkeypatch):
    checkpoints, clock, log, disk, said = writer(tmp_path, monkeypatch)
    log.error = FULL
    assert not checkpoints.save() and disk.written == ["visited.npz"]  # not tried: it would hold unlogged rows
    assert len(said) == 1 and "cannot write metrics.csv" in said[0] and "checkpoint.pt waits for them" in said[0]
    log.error = None
    assert checkpoints.save() and sorted(disk.written) == ["checkpoint.pt", "visited.npz", "visited.npz"]
    assert said[1:] == [f"zenrl: metrics.csv in {tmp_path} is written again"]  # checkpoint.pt never failed


def test_the_heartbeat_is_due_every_beat_and_soon_after_a_join_but_not_at_every_token():
    timers = Timers(last_chunk=0.0, last_heartbeat=100.0)
    assert not timers.heartbeat_due(100.0 + HEARTBEAT_S / 2, joins=0)
    assert timers.heartbeat_due(100.0 + HEARTBEAT_S, joins=0)
    now = 100.0 + HEARTBEAT_S
    assert not timers.heartbeat_due(now + JOIN_RESEND_S / 2, joins=1)  # a join, too soon after the last beat
    assert timers.heartbeat_due(now + JOIN_RESEND_S * 1.01, joins=1)
    assert not timers.heartbeat_due(now + JOIN_RESEND_S * 2.1, joins=1)  # that join is heard
    assert not timers.metrics_due(METRICS_S / 2) and timers.metrics_due(METRICS_S)
    assert not timers.metrics_due(METRICS_S * 1.5) and timers.metrics_due(METRICS_S * 2)


def test_evaluations_are_due_every_eval_every_env_steps_after_where_the_run_is(tmp_path):
    cfg = small_config(tmp_path, eval_every=1000)
    evaluations = PeriodicEvaluations(cfg, BestPolicy(tmp_path, cfg), FailedWrites(tmp_path), env_steps=2500)
    assert not evaluations.due(2999) and evaluations.due(3000)
    none = small_config(tmp_path / "none", eval_every=0)
    assert not PeriodicEvaluations(none, BestPolicy(tmp_path, none), FailedWrites(tmp_path), 0).due(10**9)


def end_of(tmp_path, monkeypatch):
    checkpoints, _, log, disk, _ = writer(tmp_path, monkeypatch)
    cfg = checkpoints.cfg
    return EndOfRun(cfg, tmp_path, checkpoints, BestPolicy(tmp_path, cfg)), checkpoints, log, disk


def finish(end: EndOfRun, checkpoints: CheckpointWriter, log: Log, asked: list) -> dict:
    return end.finish(checkpoints.updater, checkpoints.stats, "inprocess", 1, 1.5, 0.25, log.close(),
                      lambda: asked.append("stopped_by") or None,
                      lambda: asked.append("counts") or {"rejected": {}})


def test_the_end_of_a_run_writes_the_checkpoint_and_the_summary_once(tmp_path, monkeypatch):
    end, checkpoints, log, disk = end_of(tmp_path, monkeypatch)
    writes = []
    monkeypatch.setattr("zenrl.learner.end_of_run.write_json", lambda path, obj: writes.append((path, obj)))
    asked = []
    summary = finish(end, checkpoints, log, asked)
    assert writes == [(tmp_path / "summary.json", summary)] and sorted(disk.written) == ["checkpoint.pt", "visited.npz"]
    assert summary["mode"] == "inprocess" and summary["actors"] == 1 and summary["best"] is None
    assert asked == ["stopped_by", "counts"]  # once each, after the evaluation
    json.dumps(summary)


def test_the_end_of_a_run_writes_what_it_can_and_names_what_it_could_not(tmp_path, monkeypatch):
    end, checkpoints, log, disk = end_of(tmp_path, monkeypatch)
    checkpoints.written_env_steps = 32  # a checkpoint of before is on disk
    checkpoints.stats.env_steps = 64
    disk.full = {"checkpoint.pt"}
    with pytest.raises(RunFilesNotWritten) as raised:
        finish(end, checkpoints, log, [])
    message = str(raised.value)
    assert "could not write checkpoint.pt (No space left on device); summary.json is written" in message
    assert "checkpoint.pt there holds the run at 32 env steps of 64" in message
    assert (tmp_path / "summary.json").exists() and disk.written == ["visited.npz"]
