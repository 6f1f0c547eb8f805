"""Greedy evaluation: every episode runs in its own environment of one batch, from seeds apart from training."""
from __future__ import annotations

import numpy as np
import torch
from gymnasium.vector import AutoresetMode

from .envs import EVAL_SEED_OFFSET, make_vector_env


@torch.no_grad()
def evaluate_greedy(policy, env_id: str, episodes: int, seed: int, env_kwargs: dict | None = None) -> np.ndarray:
    """Returns the undiscounted return of ``episodes`` greedy episodes, in envs made with ``env_kwargs``."""
    if episodes <= 0:
        return np.zeros(0)
    env = make_vector_env(env_id, episodes, autoreset_mode=AutoresetMode.NEXT_STEP, env_kwargs=env_kwargs)
    obs, _ = env.reset(seed=EVAL_SEED_OFFSET + seed * episodes)
    returns = np.zeros(episodes)
    running = np.ones(episodes, dtype=bool)
    while running.any():
        actions = policy.act(torch.as_tensor(obs), greedy=True).actions.numpy()
        obs, reward, terminated, truncated, _ = env.step(actions)
        returns += reward * running
        running &= ~(terminated | truncated)
    env.close()
    return returns
