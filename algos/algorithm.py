"""What registers an algorithm (``Algorithm``), what it is told of its env (``EnvInfo``), and the sizes of
an on-policy batch, which its config alone sets.

Nothing here imports torch: the registry (``zenrl.algos.ALGORITHMS``) is built of these records and of
the configs, and the command line's parser reads it for every algorithm's flags. A record names the
acting and learning halves, which do import torch, with ``built_by``: their module loads when the first
policy or learner is built.
"""
from __future__ import annotations

from importlib import import_module
from typing import Any, Callable, NamedTuple

from .config import TrainConfig


class EnvInfo(NamedTuple):
    """The facts of an env id that a run needs (``zenrl.actors.envs.env_info`` finds them)."""

    obs_dim: int
    num_actions: int
    reward_threshold: float | None  # the mean return over SOLVE_WINDOW episodes that solves it
    max_episode_steps: int | None  # the time limit; no episode is longer
    obs_low: tuple[float, ...]  # the observation space's bounds, per dimension, finite
    obs_high: tuple[float, ...]
    # (lowest, highest) reward of one step, where the env declares it (its ``reward_range``); else None
    step_rewards: tuple[float, float] | None = None


class Algorithm(NamedTuple):
    name: str
    config: type[TrainConfig]
    make_policy: Callable[[TrainConfig, int, int], Any]  # (cfg, obs_dim, num_actions) -> a base.Policy nn.Module
    make_learner: Callable[[TrainConfig, EnvInfo], Any]  # -> a base.Learner
    # chunks (over all actors) in one update's share of the credit window: the chunks an on-policy update
    # needs; for REINFORCE, whose updates fill no fixed number, what keeps its actors acting through one
    chunks_per_update: Callable[[TrainConfig], int]
    summary: str  # one line for --help
    # update metrics the progress line and zenrl watch show, each with its label there: (("epsilon", "eps"),)
    headline_metrics: tuple[tuple[str, str], ...] = ()
    count_metrics: tuple[str, ...] = ()  # update metrics that are running counts, not learning curves


def chunks_per_batch(cfg) -> int:
    """Whole chunks (over all actors) in one on-policy update: ``cfg.batch_steps`` rounded up to whole
    chunks, then up to an equal share from each of the run's actors, as synchronous A2C's batch is
    n_envs x n_steps.

    Every actor works on a chunk while the learner updates, so a batch smaller than one chunk per actor
    leaves the others' chunks waiting through several updates: the policy lag would grow with the number
    of actors, and more of their data be dropped as stale. With a share from each, the lag stays near
    1 + lead_chunks / share updates however many actors there are."""
    chunks = -(-cfg.batch_steps // (cfg.chunk_steps * cfg.envs_per_actor))
    return -(-chunks // cfg.actors) * cfg.actors


def steps_per_batch(cfg) -> int:
    """Env steps in one on-policy update (``chunks_per_batch`` whole chunks)."""
    return chunks_per_batch(cfg) * cfg.chunk_steps * cfg.envs_per_actor


def built_by(module: str, name: str) -> Callable[..., Any]:
    """``zenrl.algos.<module>.<name>`` called with the arguments given, the module imported at the first call:
    how the registry names the torch halves of an algorithm without importing torch itself."""
    def build(*args):
        return getattr(import_module(f"zenrl.algos.{module}"), name)(*args)
    build.__qualname__ = f"{module}.{name}"
    return build
