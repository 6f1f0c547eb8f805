"""A NumPy ring buffer of n-step transitions for off-policy learning."""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor

from zenrl.protocol import TrajectoryChunk

from .nstep import Steps, n_step_transitions


class Transitions(NamedTuple):
    obs: Tensor  # (B, D)
    actions: Tensor  # (B,) int64
    returns: Tensor  # (B,) sum_{k<m} gamma^k r_{t+k}; with n = 1 just r_t
    next_obs: Tensor  # (B, D) s_{t+m}: at a truncation, the episode's final observation
    terminated: Tensor  # (B,) bool: no bootstrap. Truncations are not stored as terminal.
    discount: Tensor  # (B,) gamma^m, what the bootstrap value is weighted by


class ReplayBuffer:
    """A ring of m-step transitions (``add``), sampled uniformly: a segment cut short of n steps (by an
    episode's end, or by a break in an actor's stream) is still an unbiased target."""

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
        """A chunk on its own: each step as an m-step transition, its segment stopping at the episode's end
        or at the chunk's end (a learner carries segments across an actor's chunks with NStepStreams)."""
        self.add(*n_step_transitions(Steps.of(chunk), self.gamma, self.n_step))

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
