"""``zenrl.train(callback=fn)``: ``fn`` gets every metrics.csv row of the learner as it is written, and every
live metrics record of the learner and the actors, in both modes; False stops the run as Ctrl-C does, with its
checkpoint and summary, within one update, and an exception in it stops the run the same way and is then raised
again."""
from __future__ import annotations

import json
import os

import pandas as pd
import pytest

import zenrl
from tests.helpers import metrics_every
from zenrl.launch.sinks import MetricsRecord

# 4 environments, so that episodes (of 500 steps at first) end within a few thousand steps
TINY = {"mode": "inprocess", "envs_per_actor": 4, "eval_episodes": 1, "progress_every": 0}
BUDGET = 1_000_000  # never reached: the callback stops each run within a few thousand steps


def test_a_callback_sees_every_record_and_false_stops_the_run_with_its_checkpoint_and_summary(tmp_path, monkeypatch,
                                                                                             capsys):
    metrics_every(monkeypatch, 0.05)
    records: list[MetricsRecord] = []

    def callback(record: MetricsRecord) -> bool:
        records.append(record)
        return not (record.role == "learner" and record.env_steps >= 3000)

    run = zenrl.train("ppo", steps=BUDGET, run_dir=tmp_path / "run", callback=callback, **TINY)
    summary = run.summary
    assert summary["stopped_by"] == "callback"
    assert "stopped by         callback" in capsys.readouterr().out  # the result block says so
    asked_at = next(r.env_steps for r in records if r.role == "learner" and r.env_steps >= 3000)
    assert [r for r in records if r.role == "learner" and r.env_steps >= 3000] == [records[-1]]  # none after False
    assert asked_at <= summary["env_steps"] <= asked_at + 1024  # within a round or two of chunks of 128 steps
    assert zenrl.load(run.run_dir).env_steps == summary["env_steps"]  # the final checkpoint, at the stop

    assert {("learner", "0"), ("actor", "0")} <= {(r.role, r.source_id) for r in records}
    learner_steps = None
    for record in records:
        assert isinstance(record.values, dict) and record.pid == os.getpid() and record.timestamp > 0
        if record.role == "learner":
            assert record.env_steps == record.values["env_steps"]
            assert learner_steps is None or record.env_steps >= learner_steps
            learner_steps = record.env_steps
        else:  # counted in the newest learner record's env steps; before the first, in the actor's own
            assert record.env_steps == (record.values["env_steps"] if learner_steps is None else learner_steps)
    metrics = pd.read_csv(run.run_dir / "metrics.csv")
    episodes = metrics[metrics.kind == "episode"]
    assert len(episodes)
    for record in records:
        if record.role == "learner" and record.kind == "live":  # what the records say is what the run wrote
            assert record.values["episodes"] == (episodes.env_steps <= record.env_steps).sum()


def test_a_callback_that_raises_stops_the_run_cleanly_and_its_error_comes_back(tmp_path, monkeypatch, capsys):
    metrics_every(monkeypatch, 0.05)

    class Enough(Exception):
        pass

    calls = []

    def callback(record: MetricsRecord) -> None:
        calls.append(record)
        if record.env_steps >= 2000:
            raise Enough("a bug in the callback")

    with pytest.raises(Enough, match="a bug in the callback"):
        zenrl.train("ppo", steps=BUDGET, run_dir=tmp_path / "run", callback=callback, **TINY)
    assert calls[-1].env_steps >= 2000  # never called again after it raised
    assert sum(r.env_steps >= 2000 for r in calls) == 1
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["stopped_by"] == "callback raised Enough" and summary["env_steps"] < 10_000
    assert zenrl.load(tmp_path / "run").env_steps == summary["env_steps"]
    err = capsys.readouterr().err
    assert "callback raised Enough: the run stopped with its checkpoint and summary written" in err


def test_a_callback_that_is_not_a_function_is_refused_before_anything_is_written(tmp_path):
    with pytest.raises(zenrl.ConfigError, match="callback must be a function"):
        zenrl.train("ppo", run_dir=tmp_path / "run", callback="print", **TINY)
    assert not (tmp_path / "run").exists()
