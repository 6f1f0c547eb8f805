"""What registers an algorithm (``Algorithm``), what it is told of its env (``EnvInfo``), what its two halves
offer (``Policy``, ``Updater``), and the sizes of an on-policy batch, which its config alone sets.

Nothing here imports torch: the registry (``zenrl.algos.ALGORITHMS``) is built of these records and of
the configs, and the command line's parser reads it for every algorithm's flags. A record names the
acting and learning halves, which do import torch, with ``built_by``: their module loads when the first
policy or updater is built.
"""
from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any, Callable, NamedTuple, Protocol

from zenrl.protocol import TrajectoryChunk

from .config import TrainConfig
from .memory import sample_bytes, setting_need

if TYPE_CHECKING:
    import torch
    from torch import Tensor, nn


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


class Action(NamedTuple):
    actions: Tensor  # (N,) int64
    logp: Tensor  # (N,) float32, log-probability of each action under the acting policy


class Policy(Protocol):
    def act(self, obs: Tensor, env_steps: int, greedy: bool = False,
            generator: torch.Generator | None = None) -> Action:
        """Choose actions for a batch of observations; ``env_steps`` drives exploration schedules, and
        ``generator`` (the actor's own) draws the random choices."""

    def describe(self, obs: Tensor) -> dict[str, Tensor]:
        """Named outputs for the figures: (N, A) ones per action ("q", "probs"), (N,) ones ("value",
        "greedy")."""

    def state_dict(self) -> dict[str, Tensor]: ...

    def load_state_dict(self, state: dict[str, Tensor]): ...


class Updater(Protocol):
    policy: nn.Module  # the acting half it trains; its state_dict is what gets broadcast
    critic: nn.Module | None  # V(s) where the algorithm learns one (the figures draw it), else None
    weights_due: bool  # set by update() when the policy should be broadcast
    metric_names: tuple[str, ...]  # every key update() may return, for metrics.csv's header
    skipped_updates: int  # gradient steps skipped because their loss or gradient was not finite

    def observe(self, chunk: TrajectoryChunk, version: int) -> int:
        """Take a chunk acted at ``chunk.policy_version`` while the updater is at ``version``.
        Returns the number of env steps dropped as too stale (0 when all were kept)."""

    def ready(self, stalled: bool = False) -> bool:
        """Whether an update can run on what has been observed; ``stalled`` (no data for a
        while) asks it to make do with a partial batch rather than wait forever."""

    def update(self) -> dict[str, float]:
        """One update; returns ``loss_*`` terms and named metrics. An updater whose update takes many gradient
        steps asks its ``interrupted`` (``Interruptible``) between them, and ends the update early when it
        says True."""

    @property
    def holding(self) -> int:
        """Chunks observed but not yet used up (the backpressure window counts them)."""

    def state_dict(self) -> dict: ...

    def load_state_dict(self, state: dict) -> None: ...


class Algorithm(NamedTuple):
    name: str
    config: type[TrainConfig]
    make_policy: Callable[[TrainConfig, int, int], Any]  # (cfg, obs_dim, num_actions) -> a Policy nn.Module
    make_updater: Callable[[TrainConfig, EnvInfo], Any]  # -> a Updater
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


def batch_memory_need(cfg, env: EnvInfo) -> tuple[str, int]:
    """The samples of one on-policy update (``steps_per_batch``), as a config's ``memory_needs`` counts them."""
    return setting_need(cfg, "batch_steps", steps_per_batch(cfg), sample_bytes(cfg, env))


def built_by(module: str, name: str) -> Callable[..., Any]:
    """``zenrl.algos.<module>.<name>`` called with the arguments given, the module imported at the first call:
    how the registry names the torch halves of an algorithm without importing torch itself."""
    def build(*args):
        return getattr(import_module(f"zenrl.algos.{module}"), name)(*args)
    build.__qualname__ = f"{module}.{name}"
    return build
