"""The span recorder (protocol/spans.py) and bench/profile.py's tables of where a run's wait goes."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pandas as pd
import pytest

from bench import profile
from zenrl.algos import get_algorithm
from zenrl.launch import spawn
from zenrl.launch.train import train
from zenrl.protocol import spans


class Clock:
    """perf_counter and time for the recorder, moved by hand; the wall clock is 1000 s ahead."""

    def __init__(self):
        self.now = 10.0

    def perf_counter(self) -> float:
        return self.now

    def time(self) -> float:
        return self.now + 1000.0


def test_a_span_counts_its_own_seconds_apart_from_the_spans_inside_it(monkeypatch):
    clock = Clock()
    monkeypatch.setattr(spans, "time", clock)
    with spans.recording("learner-0") as recorder:
        with spans.span("update"):
            clock.now += 1.0
            for seconds in (2.0, 3.0):
                with spans.span("gradient step"):
                    clock.now += seconds
            clock.now += 0.5
        spans.moment("training done")
        clock.now += 1.0
        spans.moment("training done")  # only the first time counts
    record = recorder.record()
    assert record["name"] == "learner-0" and record["moments"] == {"training done": 1016.5}
    assert record["spans"]["update"] == {"seconds": 1.5, "count": 1, "first_start": 1010.0, "last_end": 1016.5}
    assert record["spans"]["gradient step"] == {"seconds": 5.0, "count": 2, "first_start": 1011.0,
                                                "last_end": 1016.0}


def test_spans_are_off_by_default_and_a_process_with_the_variable_writes_its_record(tmp_path):
    assert not spans.enabled() and spans.span("decode") is spans.OFF  # this process: no ZENRL_SPANS
    with spans.recording():
        assert spans.enabled()
    assert not spans.enabled()
    code = "from zenrl.protocol import spans; print(spans.enabled()); spans.moment('x')"
    env = {k: v for k, v in os.environ.items() if k not in (spans.ENV, spans.LAUNCHED_ENV)}
    off = subprocess.run([sys.executable, "-c", code], env=env, cwd=tmp_path, capture_output=True, text=True,
                         check=True)
    assert off.stdout.strip() == "False"
    env.update({spans.ENV: str(tmp_path), spans.LAUNCHED_ENV: "123.5"})
    on = subprocess.run([sys.executable, "-c", code], env=env, cwd=tmp_path, capture_output=True, text=True,
                        check=True)
    assert on.stdout.strip() == "True"
    [path] = tmp_path.glob("process-*.json")  # written at exit
    moments = json.loads(path.read_text())["moments"]
    assert moments["launched"] == 123.5 < moments["first line"] <= moments["x"] <= moments["exit"]


def test_a_profiled_run_stamps_its_children_with_their_launch(monkeypatch):
    assert (spawn.SPANS_ENV, spawn.SPANS_LAUNCHED_ENV) == (spans.ENV, spans.LAUNCHED_ENV)
    monkeypatch.delenv(spans.ENV, raising=False)
    monkeypatch.delenv(spans.LAUNCHED_ENV, raising=False)
    assert spans.LAUNCHED_ENV not in spawn.child_environment()
    monkeypatch.setenv(spans.ENV, "/tmp/spans")
    assert float(spawn.child_environment()[spans.LAUNCHED_ENV]) > 0


@pytest.mark.parametrize("algo, settings", [("ppo", {"steps": 4096}), ("dqn", {"steps": 512, "learning_starts": 128})])
def test_a_profiled_run_learns_bit_for_bit_what_an_unprofiled_one_does(tmp_path, algo, settings):
    histories = []
    for attempt in ("plain", "profiled"):
        cfg = get_algorithm(algo).config(mode="inprocess", seed=3, eval_episodes=1, run_dir=str(tmp_path / attempt),
                                         progress_every=0, **settings)
        if attempt == "plain":
            train(cfg)
        else:
            with spans.recording() as recorder:
                train(cfg)
            assert recorder.count("gradient step") > 0 and recorder.count("decode") > 0
        histories.append(pd.read_csv(tmp_path / attempt / "metrics.csv").drop(columns="wall_s"))
    assert len(histories[0]) > 0
    pd.testing.assert_frame_equal(histories[0], histories[1])


def span(seconds: float, count: int, first_start: float, last_end: float) -> dict:
    return {"seconds": seconds, "count": count, "first_start": first_start, "last_end": last_end}


def made_up_records() -> dict[str, dict]:
    """A run that waits 10 s: the learner's imports end after the command's set-up, the actor is early."""
    return {
        "bench": {"moments": {"launched": 100.0, "ended": 110.0}},
        "command": {"moments": {"first line": 100.05, "imports done": 100.3, "zenrl-learner assigned": 100.5,
                                "children ended": 109.8, "exit": 109.9}},
        "learner-0": {"moments": {"launched": 100.01, "first line": 100.04, "imports done": 101.5,
                                  "role started": 101.6, "training done": 107.0, "exit": 109.5},
                      "spans": {"session open": span(0.2, 1, 101.6, 101.8), "broadcast": span(0.1, 20, 102.0, 106.9),
                                "decode": span(0.3, 30, 102.1, 106.9), "update": span(0.5, 10, 102.2, 106.9),
                                "gradient step": span(1.0, 160, 102.2, 106.9), "save": span(0.2, 2, 107.1, 109.0),
                                "final evaluation": span(1.5, 1, 107.2, 108.8)}},
        "actor-0": {"moments": {"launched": 100.4, "first line": 100.45, "imports done": 101.0,
                                "first weights adopted": 101.9},  # before the learner's first weights: 0 s
                    "spans": {"env stepping and acting": span(3.0, 100, 102.0, 106.9)}},
    }


def test_the_rows_of_the_wait_add_up_to_it_and_split_the_training_into_spans():
    rows = {r["part"]: r for r in profile.wait_rows(made_up_records())}
    chain = [r["seconds"] for part, r in rows.items() if any(part == c[0] for c in profile.CHAIN)]
    assert rows["the wait: the command's launch to its exit"]["seconds"] == pytest.approx(10.0)
    assert sum(chain) == pytest.approx(10.0) and len(chain) == len(profile.CHAIN)
    assert rows["learner: its imports, beyond that"]["seconds"] == pytest.approx(1.0)
    assert rows["actor: start-up, until it adopts the first weights"]["seconds"] == 0.0
    assert rows[profile.TRAINING]["seconds"] == pytest.approx(5.0)  # 102.0 (first weights sent) to 107.0
    assert rows["· learner: gradient steps"]["seconds"] == 1.0 and rows["· learner: gradient steps"]["count"] == 160
    assert rows["· learner: waiting for chunks, and outside any span"]["seconds"] == pytest.approx(5.0 - 1.9)
    assert rows["· actor: env stepping and acting"]["seconds"] == 3.0
    assert rows["· learner: the rest (stopping the actors, metrics)"]["seconds"] == pytest.approx(2.0 - 1.7)
    assert rows["beside the wait, actor: imports"]["seconds"] == pytest.approx(0.55)


def test_a_moment_not_recorded_leaves_its_time_to_the_next_row():
    records = made_up_records()
    del records["actor-0"]
    rows = {r["part"]: r["seconds"] for r in profile.wait_rows(records)}
    assert rows["actor: start-up, until it adopts the first weights (not recorded: in the row below)"] is None
    assert rows[profile.TRAINING] == pytest.approx(5.0)


def test_the_learner_per_update_is_the_sum_of_its_parts_beside_the_bare_steps():
    rows = {r["part"]: r for r in profile.update_rows(made_up_records()["learner-0"], bare_step_s=0.001)}
    assert rows["gradient steps"]["seconds"] == pytest.approx(0.1) and rows["gradient steps"]["count"] == 16
    assert rows[profile.PER_UPDATE]["seconds"] == pytest.approx((0.3 + 0.5 + 1.0 + 0.1) / 10)
    assert rows[profile.BARE]["seconds"] == pytest.approx(0.016) and rows[profile.BARE]["count"] == 16
    assert profile.update_rows({"spans": {}}, 0.001) == []


def test_the_report_takes_medians_over_seeds():
    records = made_up_records()
    slower = json.loads(json.dumps(records))
    slower["bench"]["moments"]["ended"] = 112.0
    waits = [profile.wait_rows(r) for r in (records, slower, slower)]
    assert profile.median_rows(waits)[0]["seconds"] == pytest.approx(12.0)
    updates = [profile.update_rows(r["learner-0"], 0.001) for r in (records, slower, slower)]
    text, md = profile.report("ppo", waits, updates, [0, 1, 2])
    assert "median of 3 seed(s) (0, 1, 2)" in text and "11.9 x its bare gradient arithmetic" in text
    assert "· learner: gradient steps" in text and "| · learner: gradient steps |" in md
