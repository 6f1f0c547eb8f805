"""``zenrl.train(callback=fn)``: ``fn`` gets every metrics.csv row of the learner as it is written, and every
live metrics record of the learner and the actors, in both modes; False stops the run as Ctrl-C does, with its
checkpoint and summary, within one update, and an exception in it stops the run the same way and is then raised
again."""
from __future__ import annotations

import os

import pandas as pd
import pytest

import zenrl
from tests.api.test_callbacks import BUDGET
from zenrl.launch.sinks import MetricsRecord


@pytest.mark.slow
def test_a_callback_gets_a_processes_mode_runs_records_and_stops_it(tmp_path, capsys):
    records: list[MetricsRecord] = []

    def callback(record: MetricsRecord) -> bool:
        records.append(record)
        roles = {r.role for r in records}
        return not ({"learner", "actor"} <= roles and record.role == "learner" and record.env_steps > 0)

    run = zenrl.train("ppo", mode="processes", steps=BUDGET, eval_episodes=1, progress_every=0,
                      run_dir=tmp_path / "run", callback=callback)
    summary = run.summary
    assert summary["stopped_by"] == "callback" and summary["actor_restarts"] == 0
    assert 0 < summary["env_steps"] < BUDGET
    assert zenrl.load(run.run_dir).env_steps == summary["env_steps"]
    # Through the subscription to the learner's endpoint: the records come from the other processes
    assert {r.pid for r in records} & {os.getpid()} == set()
    learner_pids = {r.pid for r in records if r.role == "learner"}
    actor_pids = {r.pid for r in records if r.role == "actor"}
    assert len(learner_pids) == 1 and actor_pids and not learner_pids & actor_pids
    assert "zenrl: callback: stopping; the learner writes its checkpoint and summary" in capsys.readouterr().err


# Chunks of 128 env steps, 32 to an update: a stop that lands within an update leaves room for the
# records' way to the callback and the stop's way back, in processes mode too
ON_TIME = {"envs_per_actor": 8, "chunk_steps": 16, "batch_steps": 4096, "eval_episodes": 1, "progress_every": 0}


THRESHOLD = 20_000


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["inprocess", "processes"])
def test_a_callback_gets_every_row_and_its_stop_lands_within_one_update(tmp_path, mode):
    records: list[MetricsRecord] = []

    def callback(record: MetricsRecord) -> bool:
        records.append(record)
        return record.env_steps < THRESHOLD

    run = zenrl.train("ppo", mode=mode, steps=BUDGET, run_dir=tmp_path / "run", callback=callback, **ON_TIME)
    summary = run.summary
    assert summary["stopped_by"] == "callback"
    assert THRESHOLD <= summary["env_steps"] <= THRESHOLD + ON_TIME["batch_steps"]  # within one update's env steps
    assert zenrl.load(run.run_dir).env_steps == summary["env_steps"]

    # Every metrics.csv row before the threshold came as a record of its kind, with the row's columns
    metrics = pd.read_csv(run.run_dir / "metrics.csv")
    before = metrics[metrics.env_steps < THRESHOLD]
    for kind, column in (("episode", "episode_return"), ("update", "loss_policy")):
        rows = [r for r in records if r.kind == kind and r.env_steps < THRESHOLD]
        assert all(r.role == "learner" for r in rows)
        assert [r.env_steps for r in rows] == before[before.kind == kind].env_steps.tolist()
        assert [r.values[column] for r in rows] == pytest.approx(before[before.kind == kind][column].tolist())
    assert len(before[before.kind == "update"]) >= THRESHOLD // ON_TIME["batch_steps"]
    live = [r for r in records if r.kind == "live"]
    assert {"learner", "actor"} <= {r.role for r in live}  # and the live metrics, about once a second each
    assert len([r for r in records if r.env_steps >= THRESHOLD]) == 1  # none after the False
