"""n-step transitions for replay, built over each (actor, env) stream of consecutive chunks."""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch

from zenrl.protocol import TrajectoryChunk

from .returns import n_step_segments


class Steps(NamedTuple):
    """T consecutive steps of N envs."""

    obs: np.ndarray  # (T, N, D) s_t
    actions: np.ndarray  # (T, N) int64
    rewards: np.ndarray  # (T, N) float32
    terminated: np.ndarray  # (T, N) bool
    truncated: np.ndarray  # (T, N) bool
    next_obs: np.ndarray  # (T, N, D) s_{t+1}; at a truncation, the episode's final observation

    @classmethod
    def of(cls, chunk: TrajectoryChunk) -> "Steps":
        return cls(chunk.observations[:-1], chunk.actions, chunk.rewards, chunk.terminated, chunk.truncated,
                   chunk.next_observations())

    def then(self, later: "Steps") -> "Steps":
        return Steps(*(np.concatenate([a, b]) for a, b in zip(self, later)))

    def last(self, rows: int) -> "Steps":
        return Steps(*(x[len(x) - rows:] for x in self))


def n_step_transitions(steps: Steps, gamma: float, n: int, keep: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
    """(obs, actions, returns, next_obs, terminated, discount) of the m-step transition of each row where
    ``keep`` (T, N) holds (every row when None), in (t, n) order: m = min(n, steps to the episode's end or
    to the end of ``steps``). A termination does not bootstrap; a truncation does, from its final obs."""
    if keep is None:
        keep = np.ones(steps.actions.shape, dtype=bool)
    if not keep.any():
        dim = steps.obs.shape[2]
        return (np.zeros((0, dim), np.float32), np.zeros(0, np.int64), np.zeros(0, np.float32),
                np.zeros((0, dim), np.float32), np.zeros(0, bool), np.zeros(0, np.float32))
    # torch.tensor copies: decoded chunks are read-only views of the message bytes.
    seg = n_step_segments(torch.tensor(steps.rewards), torch.tensor(steps.terminated), torch.tensor(steps.truncated),
                          gamma, n)
    _, envs = np.nonzero(keep)  # in (t, n) order, as keep's mask takes the rows
    bootstrap_obs = steps.next_obs[seg.last.numpy()[keep], envs]  # only the rows kept: one gather, no mask after
    return (steps.obs[keep], steps.actions[keep], seg.partial_return.numpy()[keep], bootstrap_obs,
            seg.terminal.numpy()[keep], seg.discount.numpy()[keep])


class _Carry(NamedTuple):
    """The end of an actor's stream, kept for its next chunk."""

    seq: int  # of the chunk the stream ends with
    steps: Steps  # the stream's last min(n - 1, length) steps
    pending: np.ndarray  # (rows, N) bool: steps not stored yet, their n-step segment cut by the stream's end
    next_obs: np.ndarray  # (N, D) the observation the next chunk starts from
    next_episode_steps: np.ndarray  # (N,) the steps each env's episode will have taken when it starts


class NStepStreams:
    """Turns each actor's chunks into n-step transitions, carrying the steps at a chunk's end, whose n
    steps run into the next chunk, over to that chunk: a segment stops at an episode's end, not at a
    chunk's. A step is stored once its segment is whole, so the newest n - 1 steps of each (actor, env)
    wait for the actor's next chunk.

    Only a chunk that continues the stream is joined onto it: the next seq of the same actor, with as many
    envs, and per env the same episode (its ``episode_steps`` agree with the steps counted so far, and its
    first observation is the one the last chunk ended in). A gap (a chunk lost or refused), an actor
    restarted under the same id (its episodes start afresh) or a learner resumed mid-stream breaks the
    stream there: the waiting steps are stored with their segments cut where the stream stopped (an
    m-step target, m < n, bootstrapping from the last observation seen), never spliced onto steps that
    do not follow them. Memory is bounded: n - 1 steps of each env of each actor id.
    """

    def __init__(self, gamma: float, n: int):
        if n < 1:
            raise ValueError(f"n must be >= 1, got {n}")
        self.gamma, self.n = gamma, n
        self.carried: dict[int, _Carry] = {}

    def add(self, chunk: TrajectoryChunk) -> tuple[np.ndarray, ...]:
        """The transitions that are whole with this chunk, as ``n_step_transitions`` returns them."""
        steps = Steps.of(chunk)
        envs = steps.actions.shape[1]
        carry = self.carried.pop(chunk.actor_id, None)
        follows = np.zeros(envs, dtype=bool)
        done = []
        carried_rows = 0
        if carry is not None:
            follows = self._follows(carry, chunk)
            cut = carry.pending & ~follows if follows.any() else carry.pending
            done.append(n_step_transitions(carry.steps, self.gamma, self.n, cut))
            if follows.any():
                carried_rows = len(carry.steps.actions)
                steps = carry.steps.then(steps)
        length = len(steps.actions)
        rows = np.arange(length)[:, None]
        unstored = np.broadcast_to(rows >= carried_rows, steps.actions.shape).copy()  # the chunk's own steps,
        # and the carried ones not stored yet
        if carried_rows:
            unstored[:carried_rows] = carry.pending & follows
        ends = steps.terminated | steps.truncated
        episode_ends_later = np.flip(np.logical_or.accumulate(np.flip(ends, 0), axis=0), 0)
        pending = unstored & (rows + self.n > length) & ~episode_ends_later
        done.append(n_step_transitions(steps, self.gamma, self.n, unstored & ~pending))
        if self.n > 1:
            kept = min(self.n - 1, length)
            self.carried[chunk.actor_id] = _Carry(chunk.seq, steps.last(kept), pending[length - kept:],
                                                  chunk.observations[-1].copy(), _episode_steps_after(chunk))
        parts = [part for part in done if len(part[1])] or done[-1:]  # a part with no rows adds nothing
        return parts[0] if len(parts) == 1 else tuple(np.concatenate(column) for column in zip(*parts))

    @staticmethod
    def _follows(carry: _Carry, chunk: TrajectoryChunk) -> np.ndarray:
        """(N,) bool: whether each env of ``chunk`` continues the carried stream."""
        envs = chunk.actions.shape[1]
        if chunk.seq != carry.seq + 1 or carry.next_obs.shape != chunk.observations[0].shape:
            return np.zeros(envs, dtype=bool)
        return ((np.asarray(chunk.episode_steps) == carry.next_episode_steps)
                & (chunk.observations[0] == carry.next_obs).all(axis=1))


def _episode_steps_after(chunk: TrajectoryChunk) -> np.ndarray:
    """(N,) the steps each env's episode has taken at the end of ``chunk``, as the next chunk's
    ``episode_steps`` says them."""
    steps = chunk.actions.shape[0]
    done = chunk.terminated | chunk.truncated
    ended = done.any(axis=0)
    last_end = steps - 1 - np.argmax(done[::-1], axis=0)
    return np.where(ended, steps - 1 - last_end, np.asarray(chunk.episode_steps) + steps).astype(np.int64)
