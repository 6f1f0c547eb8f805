"""Greedy evaluation: every episode runs in its own environment of one batch, from seeds apart from training."""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch
from gymnasium.vector import AutoresetMode

from .envs import EVAL_SEED_OFFSET, SELECTION_SEED_SHIFT, make_vector_env


class GreedyEpisodes(NamedTuple):
    returns: np.ndarray  # (episodes,) undiscounted
    timed_out: np.ndarray  # (episodes,) bool: ended by the env's time limit, not by reaching its goal


@torch.no_grad()
def greedy_episodes(policy, env_id: str, episodes: int, seed: int, env_kwargs: dict | None = None,
                    selection: bool = False) -> GreedyEpisodes:
    """``episodes`` greedy episodes of ``policy`` in envs made with ``env_kwargs``: their returns, and which
    ran into the time limit (a greedy policy that stalls, as a constant torque that holds Acrobot's links
    still does). ``selection``: the episodes of the periodic evaluations, which choose the best policy,
    apart from the final evaluation's."""
    if episodes <= 0:
        return GreedyEpisodes(np.zeros(0), np.zeros(0, dtype=bool))
    env = make_vector_env(env_id, episodes, autoreset_mode=AutoresetMode.NEXT_STEP, env_kwargs=env_kwargs)
    obs, _ = env.reset(seed=EVAL_SEED_OFFSET + (SELECTION_SEED_SHIFT if selection else 0) + seed * episodes)
    returns = np.zeros(episodes)
    timed_out = np.zeros(episodes, dtype=bool)
    running = np.ones(episodes, dtype=bool)
    while running.any():
        actions = policy.act(torch.as_tensor(obs), greedy=True).actions.numpy()
        obs, reward, terminated, truncated, _ = env.step(actions)
        returns += reward * running
        timed_out |= running & truncated & ~terminated
        running &= ~(terminated | truncated)
    env.close()
    return GreedyEpisodes(returns, timed_out)


def evaluate_greedy(policy, env_id: str, episodes: int, seed: int, env_kwargs: dict | None = None) -> np.ndarray:
    """The undiscounted returns of ``episodes`` greedy episodes (``greedy_episodes``)."""
    return greedy_episodes(policy, env_id, episodes, seed, env_kwargs).returns
