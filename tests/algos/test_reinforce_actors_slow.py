"""REINFORCE with several actors: how many episodes each actor gives a batch (reinforce_config.episodes_share)."""
from __future__ import annotations

import pytest

from zenrl.algos import get_algorithm
from zenrl.launch.train import train


@pytest.mark.slow
def test_inprocess_run_with_eight_actors_solves_inside_the_default_budget(tmp_path):
    """Eight actor loops in lockstep (reproducible), every other setting at its default, including the
    1M-step budget, which is a third more than this seed needs; with a whole share from each actor, no
    seed solved inside it."""
    cfg = get_algorithm("reinforce").config(mode="inprocess", actors=8, seed=0, stop_when_solved=True,
                                            eval_episodes=10, run_dir=str(tmp_path), progress_every=0)
    summary = train(cfg)
    assert summary["solved"] and summary["solved_env_steps"] <= cfg.steps, summary
    assert summary["dropped_chunks"] == 0 and sorted(summary["actors_seen"]) == [str(a) for a in range(8)], summary
