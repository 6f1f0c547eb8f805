"""The messages that cross the wire between actors, the learner and watchers.

Shapes use T for the chunk's steps, N for the actor's environments, D for the
observation size, K for the number of truncated steps in the chunk and E for
the episodes that finished inside it.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

SCHEMA_VERSION = 3  # 2: Progress carries what was received, not only consumed; 3: chunks carry episode_steps


class TrajectoryChunk(NamedTuple):
    """T consecutive steps of N environments, acted by one policy version."""

    run_id: str
    actor_id: int
    seq: int  # per-actor chunk counter, starts at 0 and never repeats
    policy_version: int  # the weights version that chose these actions
    observations: np.ndarray  # (T+1, N, D) float32: row T is the obs after the chunk, to bootstrap from
    actions: np.ndarray  # (T, N) int64
    rewards: np.ndarray  # (T, N) float32
    terminated: np.ndarray  # (T, N) bool: the MDP ended; no bootstrap
    truncated: np.ndarray  # (T, N) bool: the time limit cut the episode; bootstrap from final_observations
    final_observations: np.ndarray  # (K, D) float32, the last obs of each truncated step, in (t, n) row-major order
    behaviour_logp: np.ndarray  # (T, N) float32, log pi_behaviour(a_t | s_t), for importance corrections
    episode_returns: np.ndarray  # (E,) float32 undiscounted returns of episodes that ended in this chunk
    episode_lengths: np.ndarray  # (E,) int64
    # (N,) int64: the steps each env's episode had taken before this chunk's first step (0: it starts
    # here). A learner joins an episode's pieces only where these agree with what it holds, so it never
    # splices a dead actor's open episode onto its successor's, nor takes a mid-episode piece for a start.
    episode_steps: np.ndarray

    @property
    def num_steps(self) -> int:
        """Environment steps in this chunk (T * N)."""
        return int(self.actions.size)

    def next_observations(self, out: np.ndarray | None = None) -> np.ndarray:
        """(T, N, D) s_{t+1} for every step; at a truncation, the episode's final obs. Written into
        ``out`` when given (this chunk's columns of a batch's array), else into a new array.

        After a termination the row holds the next episode's first obs; it is
        never bootstrapped from, because (1 - terminated) masks it.
        """
        if out is None:
            out = np.empty(self.observations[1:].shape, self.observations.dtype)
        out[...] = self.observations[1:]
        out[self.truncated] = self.final_observations
        return out


class Weights(NamedTuple):
    """A versioned copy of the acting network, broadcast by the learner."""

    run_id: str
    version: int  # increases by one with each broadcast; actors never go back
    env_steps: int  # the learner's global env-step count, which drives exploration schedules
    arrays: dict[str, np.ndarray]  # parameter name -> float32 array (a torch state_dict)


class Metrics(NamedTuple):
    """Named numbers from one role, readable by any Zenoh client (docs/architecture.md)."""

    run_id: str
    role: str  # "learner" or "actor"
    source_id: str
    host: str
    pid: int
    timestamp: float  # seconds since the epoch
    values: dict[str, float]
    # "" for a role's live metrics (about once a second); "episode", "update" or "eval" for a learner's
    # metrics.csv row of that kind, sent as it is written, whose values are the row's columns
    row: str = ""


class Progress(NamedTuple):
    """What the learner has consumed, per actor: the explicit backpressure signal.

    An actor publishes a chunk only while its chunks that the learner has not yet
    consumed stay within its window, so it can never run further ahead of learning
    than the window allows, whatever the transport buffers. ``received`` lets an actor whose
    connection broke count the chunks that were lost with it (they will never be
    consumed) out of its window.
    """

    run_id: str
    version: int  # the newest weights version the learner has published
    env_steps: int
    consumed: dict[int, int]  # actor id -> highest chunk seq the learner is done with
    received: dict[int, int]  # actor id -> highest chunk seq the learner has received


class RunConfig(NamedTuple):
    """The run's full configuration, so an actor started with only ``--run-id`` and ``--connect``
    builds exactly the learner's network and environments."""

    run_id: str
    config: dict  # TrainConfig fields of the learner's algorithm


class Stop(NamedTuple):
    """The learner is done; actors of this run exit."""

    run_id: str
    reason: str
