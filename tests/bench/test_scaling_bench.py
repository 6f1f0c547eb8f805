"""bench/scaling.py and the learner counters it reads: busy fraction, chunks received."""
from __future__ import annotations

import argparse

import pytest

from bench import scaling
from zenrl.algos import get_algorithm
from zenrl.launch.train import train


def test_a_learner_reports_its_busy_fraction_and_the_chunks_it_took(tmp_path):
    cfg = get_algorithm("ac").config(mode="inprocess", actors=2, seed=1, steps=6_000, eval_episodes=1,
                                     run_dir=str(tmp_path), progress_every=0)
    summary = train(cfg)
    assert 0 < summary["learner_busy_fraction"] <= 1
    assert summary["chunks_received"] == sum(a["chunks"] for a in summary["actors_seen"].values()) > 0
    assert summary["chunks_received"] * cfg.chunk_steps * cfg.envs_per_actor == summary["env_steps"]
    assert summary["dropped_chunks"] <= summary["chunks_received"]


def test_actor_counts_are_distinct_positive_integers_and_names_are_known_ones():
    assert scaling.int_list("1,2,4,8") == [1, 2, 4, 8]
    with pytest.raises(argparse.ArgumentTypeError):
        scaling.int_list("0,1")
    with pytest.raises(argparse.ArgumentTypeError):
        scaling.name_list("ppo,sac", ("dqn", "ppo"), "--algos")


def test_an_end_to_end_row_takes_medians_over_seeds(tmp_path):
    def run(seed, solved, **extra):
        return {"seed": seed, "solved": solved, "solved_wall_s": 10.0 + seed if solved else None,
                "solved_env_steps": 1000 * (seed + 1) if solved else None, "env_steps_per_s": 100.0 * (seed + 1),
                "learner_busy_fraction": 0.1 * (seed + 1), "mean_policy_lag": 1.0, "dropped_chunks": seed,
                "eval_mean": -80.0 - seed, **extra}
    runs = [run(0, True, chunks_received=10), run(1, True, chunks_received=10), run(2, False, chunks_received=10)]
    row = scaling.e2e_row("ppo", 4, runs, tmp_path)  # no metrics.csv: no start-up-free rate
    assert row["seeds solved"] == "2/3"
    assert row["processes on cores"] == f"5 on {scaling.cores()}" + (" (shared)" if scaling.cores() < 5 else "")
    assert row["median s to solve"] == 10.5 and row["median env steps to solve"] == 1500
    assert row["median env steps/s"] == 200.0 and row["median learner busy"] == pytest.approx(0.2)
    assert row["median dropped fraction"] == pytest.approx(0.1) and row["median greedy eval"] == -81.0
    assert row["median env steps/s after start-up"] is None
    old = {k: v for k, v in run(0, False).items() if k != "learner_busy_fraction"}  # a summary from before
    row = scaling.e2e_row("ppo", 1, [old], tmp_path)
    assert row["median learner busy"] is None and row["median dropped fraction"] is None
    assert row["median s to solve"] is None and row["seeds solved"] == "0/1"
    shown = scaling.formatted([row], scaling.E2E_FORMATS)[0]
    assert shown["median learner busy"] == "" and shown["median env steps/s"] == "100"


def test_a_broadcast_reaches_every_subscriber_process():
    rows = scaling.run_broadcast(["ppo"], [2], broadcasts=5, burst_s=0.2)
    (row,) = rows
    assert row["subscribers"] == 2 and row["payload bytes"] > 1000
    assert 0 < row["median ms to all received"] <= row["p90 ms to all received"]
    assert row["bytes/s"] == pytest.approx(2 * row["payload bytes"] * row["back-to-back broadcasts/s"])
