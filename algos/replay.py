"""A NumPy ring buffer of n-step transitions for off-policy learning."""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor

from zenrl.protocol import TrajectoryChunk

from .returns import n_step_segments


class Transitions(NamedTuple):
    obs: Tensor  # (B, D)
    actions: Tensor  # (B,) int64
    returns: Tensor  # (B,) sum_{k<m} gamma^k r_{t+k}; with n = 1 just r_t
    next_obs: Tensor  # (B, D) s_{t+m}: at a truncation, the episode's final observation
    terminated: Tensor  # (B,) bool: no bootstrap. Truncations are not stored as terminal.
    discount: Tensor  # (B,) gamma^m, what the bootstrap value is weighted by


class ReplayBuffer:
    """Stores each step of a chunk as an m-step transition, m = min(n, steps to the episode's
    end or the chunk's end): a segment cut short by the chunk is still an unbiased target."""

    FIELDS = ("obs", "actions", "returns", "next_obs", "terminated", "discount")

    def __init__(self, capacity: int, obs_dim: int, gamma: float, n_step: int = 1, seed: int = 0):
        self.capacity, self.gamma, self.n_step = capacity, gamma, n_step
        self.obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.actions = np.zeros(capacity, dtype=np.int64)
        self.returns = np.zeros(capacity, dtype=np.float32)
        self.terminated = np.zeros(capacity, dtype=bool)
        self.discount = np.zeros(capacity, dtype=np.float32)
        self.size = 0
        self.cursor = 0
        self.rng = np.random.default_rng(seed)

    def add_chunk(self, chunk: TrajectoryChunk) -> None:
        dim = self.obs.shape[1]
        # torch.tensor copies: decoded chunks are read-only views of the message bytes.
        seg = n_step_segments(torch.tensor(chunk.rewards), torch.tensor(chunk.terminated),
                              torch.tensor(chunk.truncated), self.gamma, self.n_step)
        envs = np.arange(chunk.actions.shape[1])[None, :]
        bootstrap_obs = chunk.next_observations()[seg.last.numpy(), envs]
        self.add(chunk.observations[:-1].reshape(-1, dim), chunk.actions.reshape(-1),
                 seg.partial_return.numpy().reshape(-1), bootstrap_obs.reshape(-1, dim),
                 seg.terminal.numpy().reshape(-1), seg.discount.numpy().reshape(-1))

    def add(self, obs, actions, returns, next_obs, terminated, discount) -> None:
        columns = (obs, actions, returns, next_obs, terminated, discount)
        n = len(actions)
        if n > self.capacity:  # only the newest fit
            columns = tuple(x[-self.capacity:] for x in columns)
            n = self.capacity
        index = (self.cursor + np.arange(n)) % self.capacity
        for name, values in zip(self.FIELDS, columns):
            getattr(self, name)[index] = values
        self.cursor = (self.cursor + n) % self.capacity
        self.size = min(self.size + n, self.capacity)

    def sample(self, batch_size: int) -> Transitions:
        index = self.rng.integers(0, self.size, size=batch_size)
        return Transitions(*(torch.as_tensor(getattr(self, name)[index]) for name in self.FIELDS))
