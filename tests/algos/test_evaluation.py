"""The greedy evaluation: returns, and which episodes ran into the time limit (the stall bench/quality.py counts)."""
from __future__ import annotations

import numpy as np
import torch

from zenrl.actors.evaluate import evaluate_greedy, greedy_episodes
from zenrl.algos.algorithm import Action


class Constant:
    """A policy that always takes one action, whatever it sees."""

    def __init__(self, action: int):
        self.action = action

    def act(self, obs, greedy=False):
        return Action(torch.full((len(obs),), self.action, dtype=torch.int64), torch.zeros(len(obs)))


class SwingWithTheVelocity:
    """Torque along the second joint's angular velocity (obs[5]): a pump that swings Acrobot up within the limit."""

    def act(self, obs, greedy=False):
        return Action(torch.where(obs[:, 5] > 0, 2, 0).to(torch.int64), torch.zeros(len(obs)))


def test_a_policy_that_holds_still_times_out_on_every_episode():
    episodes = greedy_episodes(Constant(1), "Acrobot-v1", 6, seed=3)
    assert list(episodes.returns) == [-500.0] * 6
    assert episodes.timed_out.all()


def test_episodes_that_reach_the_goal_are_not_timeouts_and_evaluate_greedy_gives_the_same_returns():
    episodes = greedy_episodes(SwingWithTheVelocity(), "Acrobot-v1", 8, seed=0)
    assert (episodes.returns > -500).all() and not episodes.timed_out.any()
    np.testing.assert_array_equal(evaluate_greedy(SwingWithTheVelocity(), "Acrobot-v1", 8, seed=0), episodes.returns)
    assert greedy_episodes(Constant(1), "Acrobot-v1", 0, seed=0).timed_out.shape == (0,)
