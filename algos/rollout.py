"""On-policy batches: chunks gathered until an update has enough, stale ones dropped."""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor

from zenrl.protocol import TrajectoryChunk


class Rollout(NamedTuple):
    """Chunks side by side along the env axis: each column is one env's T-step segment."""

    obs: Tensor  # (T, B, D)
    next_obs: Tensor  # (T, B, D), final observations at truncations
    actions: Tensor  # (T, B) int64
    rewards: Tensor  # (T, B)
    terminated: Tensor  # (T, B) bool
    truncated: Tensor  # (T, B) bool
    behaviour_logp: Tensor  # (T, B)
    policy_lag: Tensor  # (T, B) learner version minus acting version, per step

    @property
    def num_steps(self) -> int:
        return int(self.actions.numel())


def stack_chunks(chunks: list[TrajectoryChunk], lags: list[int]) -> Rollout:
    """Join chunks of equal length T along the env axis."""
    def cat(arrays, axis=1):
        return torch.as_tensor(np.concatenate(arrays, axis=axis))

    obs = cat([c.observations[:-1] for c in chunks])
    next_obs = np.empty(obs.shape, chunks[0].observations.dtype)
    start = 0
    for c in chunks:  # each chunk's next observations written straight into its columns of the batch
        c.next_observations(out=next_obs[:, start:start + c.actions.shape[1]])
        start += c.actions.shape[1]
    return Rollout(
        obs=obs,
        next_obs=torch.as_tensor(next_obs),
        actions=cat([c.actions for c in chunks]),
        rewards=cat([c.rewards for c in chunks]),
        terminated=cat([c.terminated for c in chunks]),
        truncated=cat([c.truncated for c in chunks]),
        behaviour_logp=cat([c.behaviour_logp for c in chunks]),
        policy_lag=cat([np.full(c.actions.shape, lag, dtype=np.float32) for c, lag in zip(chunks, lags)]),
    )


class RolloutCollector:
    """Holds on-policy chunks until ``steps_per_update`` env steps are there.

    Data acted by weights more than ``max_policy_lag`` versions old is dropped
    on arrival and counted by the caller. A batch stacks chunks side by side, so
    they must be equally long: every actor of a run makes chunks of the run's
    ``chunk_steps`` (they take the learner's config), and a chunk of any other
    length is dropped. (Letting the first chunk of a batch set the length let one
    1-step chunk make the collector drop every real chunk after it.)
    """

    def __init__(self, steps_per_update: int, max_policy_lag: int, chunk_steps: int):
        self.steps_per_update = steps_per_update
        self.max_policy_lag = max_policy_lag
        self.chunk_steps = chunk_steps
        self.chunks: list[TrajectoryChunk] = []
        self.lags: list[int] = []

    def add(self, chunk: TrajectoryChunk, version: int) -> int:
        """Returns the env steps dropped (0 when the chunk was kept)."""
        lag = version - chunk.policy_version
        if lag > self.max_policy_lag or lag < 0:
            return chunk.num_steps
        if chunk.actions.shape[0] != self.chunk_steps:
            return chunk.num_steps
        self.chunks.append(chunk)
        self.lags.append(lag)
        return 0

    @property
    def steps(self) -> int:
        return sum(c.num_steps for c in self.chunks)

    def ready(self, stalled: bool = False) -> bool:
        """Enough for an update, or, when no data has come for a while, whatever is here: an
        actor that died must not leave the learner waiting for a batch that cannot fill."""
        return self.steps >= self.steps_per_update or (stalled and bool(self.chunks))

    def take(self) -> Rollout:
        rollout = stack_chunks(self.chunks, self.lags)
        self.chunks, self.lags = [], []
        return rollout
