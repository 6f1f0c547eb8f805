"""A NumPy ring buffer of transitions for off-policy learning."""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor

from protocol import TrajectoryChunk


class Transitions(NamedTuple):
    obs: Tensor  # (B, D)
    actions: Tensor  # (B,) int64
    rewards: Tensor  # (B,)
    next_obs: Tensor  # (B, D): at a truncation, the episode's final observation
    terminated: Tensor  # (B,) bool: no bootstrap. Truncations are not stored as terminal.


class ReplayBuffer:
    def __init__(self, capacity: int, obs_dim: int, seed: int = 0):
        self.capacity = capacity
        self.obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.actions = np.zeros(capacity, dtype=np.int64)
        self.rewards = np.zeros(capacity, dtype=np.float32)
        self.terminated = np.zeros(capacity, dtype=bool)
        self.size = 0
        self.cursor = 0
        self.rng = np.random.default_rng(seed)

    def add_chunk(self, chunk: TrajectoryChunk) -> None:
        dim = self.obs.shape[1]
        self.add(chunk.observations[:-1].reshape(-1, dim), chunk.actions.reshape(-1), chunk.rewards.reshape(-1),
                 chunk.next_observations().reshape(-1, dim), chunk.terminated.reshape(-1))

    def add(self, obs, actions, rewards, next_obs, terminated) -> None:
        n = len(actions)
        if n > self.capacity:  # only the newest fit
            obs, actions, rewards, next_obs, terminated = (x[-self.capacity:] for x in
                                                           (obs, actions, rewards, next_obs, terminated))
            n = self.capacity
        index = (self.cursor + np.arange(n)) % self.capacity
        self.obs[index] = obs
        self.actions[index] = actions
        self.rewards[index] = rewards
        self.next_obs[index] = next_obs
        self.terminated[index] = terminated
        self.cursor = (self.cursor + n) % self.capacity
        self.size = min(self.size + n, self.capacity)

    def sample(self, batch_size: int) -> Transitions:
        index = self.rng.integers(0, self.size, size=batch_size)
        return Transitions(*(torch.as_tensor(x[index]) for x in
                             (self.obs, self.actions, self.rewards, self.next_obs, self.terminated)))
