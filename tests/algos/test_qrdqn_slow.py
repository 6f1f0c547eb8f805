"""QR-DQN: the quantile Huber loss, its n-step targets from the target network, one update, its maps,
and a seeded run that learns."""
from __future__ import annotations

import numpy as np
import pytest

import zenrl
from tests.algos.test_qrdqn import QRDQN
from tests.algos.test_training_slow import EVAL_FLOOR, _short
from zenrl.launch.train import train

# In-process with the defaults, seeds 0-4 solved at 21,600, 20,800, 21,504, 18,368 and 18,112 env steps and
# evaluated at -94.1, -91.1, -80.2, -98.8 and -90.1. The budget is 1.4 times the slowest seed's need, as
# test_training_slow.py's: the margin is for other platforms' floating point.
SOLVED_BY = int(1.4 * 21_600)


@pytest.mark.slow
def test_inprocess_qrdqn_learns_to_solve(tmp_path):
    """Seed 4, the quickest of 0-4, with the defaults solves within budget and its greedy policy
    evaluates at -110 or better over 100 fresh episodes; like DQN's, it keeps its default --steps (the
    learning rate falls over them) and stops when solved."""
    cfg = QRDQN.config(mode="inprocess", seed=4, stop_when_solved=True, run_dir=str(tmp_path), progress_every=0)
    summary = train(cfg)
    assert summary["solved"] and summary["solved_env_steps"] <= SOLVED_BY, _short(summary)
    assert summary["eval_mean"] >= EVAL_FLOOR, _short(summary)
    agent = zenrl.load(tmp_path)
    assert agent.algo == "qrdqn" and set(agent.describe(np.zeros(6, np.float32))) >= {"q", "return_std"}
