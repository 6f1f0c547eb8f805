"""Whole episodes, assembled from the chunks of many actors, for Monte Carlo methods."""
from __future__ import annotations

from collections import Counter, OrderedDict
from collections.abc import Iterable
from typing import NamedTuple

import numpy as np

from zenrl.protocol import TrajectoryChunk


class Episode(NamedTuple):
    obs: np.ndarray  # (L, D)
    actions: np.ndarray  # (L,)
    rewards: np.ndarray  # (L,)
    behaviour_logp: np.ndarray  # (L,)
    policy_version: np.ndarray  # (L,) the weights version that acted each step
    terminated: bool  # ended in a terminal state (else the time limit cut it)
    final_obs: np.ndarray  # (D,) the observation after the last step
    actor: int = -1  # the actor that acted it (-1: not known)


class _Segment(NamedTuple):
    obs: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    logp: np.ndarray
    version: np.ndarray


class EpisodeAssembler:
    """Keeps each (actor, env) stream's unfinished episode; emits an Episode when it ends.

    A stream that skips a chunk (dropped in transit, or the actor restarted) loses
    its unfinished episode rather than splicing two pieces that do not belong together, and
    so does one whose chunk's ``episode_steps`` disagree with the episode held: a restarted
    actor's first chunk starts every episode at 0, and a piece of an episode whose beginning
    was never seen (after a learner's resume) is dropped up to its end.
    An episode whose newest step was acted more than ``max_policy_lag`` versions before the
    learner's version when it completes is dropped; versions only grow, so it could never become
    fresh again. Its newest step, not its first: a 500-step time-out spans several versions (7.4 of
    them with 4 actors), and judged by its first step it was the long episodes that got dropped. The
    older steps of a kept episode are corrected by REINFORCE's per-step weight min(1, pi/mu), which
    is approximate: it reweights each step's action, not the later actions its Monte Carlo return
    also depends on.

    Memory is bounded whoever sends the chunks. An actor has one open episode per env, and a chunk
    is no wider than the run's envs_per_actor (the decoder checks), so that bounds each actor; in
    all, at most ``max_open`` episodes stay open: past that the one left longest without a step is
    evicted, and so is an episode longer than ``max_length`` (the env's time limit), which no env
    makes. Both are counted in ``evicted``. Segments are copies, so an open episode never keeps a
    whole chunk's payload alive.
    """

    def __init__(self, max_policy_lag: int, max_open: int = 4096, max_length: int | None = None):
        self.max_policy_lag = max_policy_lag
        self.max_open, self.max_length = max_open, max_length
        # (actor, env) -> segments, least recently extended first
        self.open: OrderedDict[tuple[int, int], list[_Segment]] = OrderedDict()
        self.open_steps: dict[tuple[int, int], int] = {}
        self.next_seq: dict[int, int] = {}
        self.complete: list[Episode] = []
        self.evicted = 0

    def add(self, chunk: TrajectoryChunk, version: int) -> int:
        """Returns the env steps thrown away: episodes whose beginning was lost, or too stale."""
        lost = 0
        if self.next_seq.get(chunk.actor_id, chunk.seq) != chunk.seq:
            for key in [k for k in self.open if k[0] == chunk.actor_id]:
                lost += self._discard(key)
        self.next_seq[chunk.actor_id] = chunk.seq + 1
        steps, envs = chunk.actions.shape
        done = chunk.terminated | chunk.truncated
        truncation_index = {tuple(ij): k for k, ij in enumerate(np.argwhere(chunk.truncated))}
        version_row = np.full(steps, chunk.policy_version, dtype=np.int64)
        for env in range(envs):
            start, ends = 0, np.flatnonzero(done[:, env])
            key = (chunk.actor_id, env)
            carried = int(chunk.episode_steps[env])
            if carried != self.open_steps.get(key, 0):
                # The piece does not continue what we hold: the actor restarted (its episodes start
                # afresh at 0), or we never saw this episode's beginning (a learner resumed under a
                # running actor). What we hold is no longer an episode's start, and neither is a piece
                # that does not start at 0: drop both, the piece up to its episode's end.
                if key in self.open:
                    lost += self._discard(key)
                if carried:
                    start = int(ends[0]) + 1 if len(ends) else steps
                    lost += start
                    ends = ends[1:]
            for end in ends:
                self._extend(chunk, env, start, end + 1, version_row)
                final = (chunk.final_observations[truncation_index[(end, env)]] if chunk.truncated[end, env]
                         else chunk.observations[end + 1, env])
                lost += self._close(chunk.actor_id, env, bool(chunk.terminated[end, env]), final, version)
                start = end + 1
            if start < steps:
                self._extend(chunk, env, start, steps, version_row)
        return lost + self._evict(chunk.actor_id, envs)

    def _extend(self, chunk: TrajectoryChunk, env: int, start: int, stop: int, version_row: np.ndarray) -> None:
        key = (chunk.actor_id, env)
        self.open.setdefault(key, []).append(_Segment(
            chunk.observations[start:stop, env].copy(), chunk.actions[start:stop, env].copy(),
            chunk.rewards[start:stop, env].copy(), chunk.behaviour_logp[start:stop, env].copy(),
            version_row[start:stop]))
        self.open.move_to_end(key)
        self.open_steps[key] = self.open_steps.get(key, 0) + stop - start

    def _discard(self, key: tuple[int, int]) -> int:
        """Forget a stream's open episode; returns its steps."""
        del self.open[key]
        return self.open_steps.pop(key)

    def _evict(self, actor: int, envs: int) -> int:
        """Enforce the bounds on open episodes after a chunk of ``actor``; returns the steps thrown away."""
        lost = 0
        if self.max_length is not None:
            for key in [(actor, env) for env in range(envs) if self.open_steps.get((actor, env), 0) > self.max_length]:
                lost += self._discard(key)
                self.evicted += 1
        while len(self.open) > self.max_open:
            lost += self._discard(next(iter(self.open)))  # the one left longest without a step
            self.evicted += 1
        return lost

    def _close(self, actor: int, env: int, terminated: bool, final_obs: np.ndarray, version: int) -> int:
        """Emit the stream's episode; returns its length if it was dropped as stale, else 0."""
        segments = self.open.pop((actor, env))
        self.open_steps.pop((actor, env))
        if version - int(segments[-1].version.max()) > self.max_policy_lag:
            return sum(len(s.actions) for s in segments)
        self.complete.append(Episode(
            obs=np.concatenate([s.obs for s in segments]), actions=np.concatenate([s.actions for s in segments]),
            rewards=np.concatenate([s.rewards for s in segments]),
            behaviour_logp=np.concatenate([s.logp for s in segments]),
            policy_version=np.concatenate([s.version for s in segments]), terminated=terminated, final_obs=final_obs,
            actor=actor))
        return 0

    def complete_by_actor(self) -> Counter[int]:
        """How many complete episodes each actor has waiting."""
        return Counter(e.actor for e in self.complete)

    def take_shares(self, share: int, actors: Iterable[int]) -> list[Episode]:
        """The oldest ``share`` complete episodes of each of ``actors`` (fewer where it has fewer), in the
        order they completed; the rest wait for a later batch."""
        wanted = dict.fromkeys(actors, share)
        taken, kept = [], []
        for episode in self.complete:
            if wanted.get(episode.actor, 0) > 0:
                wanted[episode.actor] -= 1
                taken.append(episode)
            else:
                kept.append(episode)
        self.complete = kept
        return taken
