"""The fixtures the api tests share: runs made once for the session (read them only)."""
from __future__ import annotations

import pytest

import zenrl


@pytest.fixture(scope="session")
def ppo_run(tmp_path_factory):
    """PPO trained in-process until it solves (seed 0 solves near 190k steps; the budget leaves 2x)."""
    run_dir = tmp_path_factory.mktemp("api") / "ppo"
    return zenrl.train(algo="ppo", mode="inprocess", seed=0, steps=400_000, stop_when_solved=True,
                       eval_episodes=10, progress_every=0, run_dir=str(run_dir))


@pytest.fixture(scope="session")
def dqn_run(tmp_path_factory):
    """A short DQN run whose epsilon has decayed to its end (it need not have learned)."""
    run_dir = tmp_path_factory.mktemp("api") / "dqn"
    return zenrl.train(algo="dqn", mode="inprocess", steps=3000, eps_decay_steps=1000, learning_starts=500,
                       hidden=(32, 32), eval_episodes=0, progress_every=0, run_dir=str(run_dir))


@pytest.fixture(scope="session")
def runs(finished_runs):
    """The folder of the session's short PPO run and short DQN run, ``runs / "ppo"`` and ``runs / "dqn"``
    (they need not have learned: the figures draw what is there). Read them only."""
    assert finished_runs["dqn"].parent == finished_runs["ppo"].parent
    return finished_runs["ppo"].parent


@pytest.fixture(scope="session")
def ppo(finished_runs):
    return zenrl.Run(finished_runs["ppo"])
