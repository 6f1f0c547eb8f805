"""The learner counters bench/scaling.py reads: busy fraction, chunks received."""
from __future__ import annotations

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
