"""The two halves of an algorithm, the record that registers one, and what it is told of its env.

An algorithm is one file that defines

* a config (a ``TrainConfig`` subclass with its hyperparameters and defaults),
* an acting half, ``Policy``: the ``nn.Module`` whose weights are broadcast and
  with which actors choose actions, and
* a learning half, ``Learner``: what the learner process feeds chunks to,

and registers them in an ``Algorithm`` record. The learner process drives the learning half like this::

    learner = algorithm.make_learner(cfg, env)   # env: the EnvInfo of cfg.env_id
    for chunk in chunks:                  # validated TrajectoryChunks from any actor
        learner.observe(chunk, version)
        while learner.ready():
            metrics = learner.update()    # {"loss_...": ..., "entropy": ...}
            if learner.weights_due:
                publish(learner.policy.state_dict())

and an actor drives the acting half like this::

    policy = algorithm.make_policy(cfg, env.obs_dim, env.num_actions)
    policy.load_state_dict(weights)       # whenever newer weights arrive
    actions, logp = policy.act(obs, env_steps)

The ``nn.Module`` classes themselves (``CategoricalPolicy``, ``ValueNet``, ``ObservationNormalizer``,
``mlp``) are in networks.py, which loads torch: an algorithm file reaches them through
``networks = lazy_import("zenrl.algos.networks")`` and names torch with ``lazy_import("torch")``
(lazy.py), so that importing it, as the command line's parser does for every algorithm's flags, imports
no torch. They are still importable from here.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Callable, NamedTuple, Protocol

from zenrl.protocol import TrajectoryChunk

from .adam import Adam
from .config import TrainConfig
from .lazy import lazy_import

if TYPE_CHECKING:
    from torch import Tensor, nn

    from .networks import CategoricalPolicy

torch = lazy_import("torch")
networks = lazy_import("zenrl.algos.networks")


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


class Learner(Protocol):
    policy: nn.Module  # the acting half it trains; its state_dict is what gets broadcast
    critic: nn.Module | None  # V(s) where the algorithm learns one (the figures draw it), else None
    weights_due: bool  # set by update() when the policy should be broadcast
    metric_names: tuple[str, ...]  # every key update() may return, for metrics.csv's header
    skipped_updates: int  # gradient steps skipped because their loss or gradient was not finite

    def observe(self, chunk: TrajectoryChunk, version: int) -> int:
        """Take a chunk acted at ``chunk.policy_version`` while the learner is at ``version``.
        Returns the number of env steps dropped as too stale (0 when all were kept)."""

    def ready(self, stalled: bool = False) -> bool:
        """Whether an update can run on what has been observed; ``stalled`` (no data for a
        while) asks it to make do with a partial batch rather than wait forever."""

    def update(self) -> dict[str, float]:
        """One update; returns ``loss_*`` terms and named metrics. A learner whose update takes many gradient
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
    make_policy: Callable[[TrainConfig, int, int], nn.Module]  # (cfg, obs_dim, num_actions)
    make_learner: Callable[[TrainConfig, EnvInfo], Learner]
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


def categorical_policy(cfg: TrainConfig, obs_dim: int, num_actions: int) -> CategoricalPolicy:
    """A ``networks.CategoricalPolicy``, the acting half of every policy-gradient method here: an
    ``Algorithm``'s ``make_policy`` that loads torch when called, not when named."""
    return networks.CategoricalPolicy(cfg, obs_dim, num_actions)


_IN_NETWORKS = ("mlp", "ObservationNormalizer", "CategoricalPolicy", "ValueNet")


def __getattr__(name: str):
    """``from zenrl.algos.base import CategoricalPolicy`` and the other networks, loading torch then."""
    if name in _IN_NETWORKS:
        return getattr(networks, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


class ChunkBatchLearning:
    """``observe``, ``ready`` and ``holding`` of learners that update on batches of whole chunks
    (PPO, actor-critic): they keep their chunks in ``self.rollouts``, a RolloutCollector."""

    def observe(self, chunk: TrajectoryChunk, version: int) -> int:
        return self.rollouts.add(chunk, version)

    def ready(self, stalled: bool = False) -> bool:
        return self.rollouts.ready(stalled)

    @property
    def holding(self) -> int:
        return len(self.rollouts.chunks)


def never() -> bool:
    return False


class Interruptible:
    """``interrupted``: what a learner asks between the gradient steps of one update; True (a stop was
    asked, or the supervisor is gone) ends the update after the step it has taken, so a long update never
    holds a stop back for longer than one gradient step. The learner loop sets it; by itself it never says
    True."""

    interrupted: Callable[[], bool] = staticmethod(never)


class SavesParts:
    """``state_dict``/``load_state_dict`` over the networks and optimisers that ``parts()`` names and the
    numbers that ``counters`` names, so a learner's checkpoint is plain state dicts and numbers that load
    with weights_only=True."""

    counters: tuple[str, ...] = ()

    def state_dict(self) -> dict:
        return {**{name: part.state_dict() for name, part in self.parts().items()},
                **{name: getattr(self, name) for name in self.counters}}

    def load_state_dict(self, state: dict) -> None:
        for name, part in self.parts().items():
            part.load_state_dict(state[name])
        for name in self.counters:
            setattr(self, name, state[name])


def annealed(rate: float, done: float, budget: float) -> float:
    """``rate`` falling linearly to 0 over ``budget``: rate x (1 - done / budget), and 0 past it."""
    return rate * max(0.0, 1.0 - done / budget)


def set_annealed_rates(optimizer: Adam, done: float, budget: float, *rates: float) -> None:
    """Each of ``optimizer``'s parameter groups, in order, at its rate of ``rates`` ``annealed`` over ``budget``."""
    if len(rates) != len(optimizer.param_groups):
        raise ValueError(f"{len(rates)} rates for {len(optimizer.param_groups)} parameter groups")
    for group, rate in zip(optimizer.param_groups, rates):
        group["lr"] = annealed(rate, done, budget)


def clip_and_step(optimizer: Adam, loss: Tensor, parameters, max_grad_norm: float) -> float | None:
    """Backward, clip the global gradient norm of ``parameters`` (a tensor or an iterable of them, of one
    dtype), step; returns the norm before clipping.

    A loss or gradient that is not finite skips the step and returns None: one bad sample (a chunk
    that got past validation, an overflow) must never reach the weights, which actors then refuse or
    act on with NaN probabilities. The caller counts the skip (``skipped_updates``)."""
    norms = clip_apart_and_step(optimizer, loss, [parameters], max_grad_norm)
    return None if norms is None else norms[0]


def clip_apart_and_step(optimizer: Adam, loss: Tensor, groups, max_grad_norm: float) -> list[float] | None:
    """``clip_and_step`` with each of ``groups`` (each a tensor or an iterable of them) clipped to
    ``max_grad_norm`` on its own: a policy's and a critic's gradients, whose norms differ by a hundred
    times early on, so that a clip of both together rescales the policy's step by the critic's error.
    Returns each group's norm before clipping, or None where the loss or any gradient is not finite."""
    optimizer.zero_grad()
    if not torch.isfinite(loss):
        return None
    loss.backward()
    clipped, norms = [], []
    for parameters in groups:
        # torch.nn.utils.clip_grad_norm_'s arithmetic, bit for bit for one dtype, without its grouping of the
        # tensors by device and dtype on every call, which costs twice the clipping itself at these sizes
        grads = [p.grad for p in ([parameters] if isinstance(parameters, torch.Tensor) else parameters)
                 if p.grad is not None]
        if not grads:  # the loss reaches none of them: nothing to clip
            norms.append(0.0)
            continue
        total = torch.linalg.vector_norm(torch.stack(torch._foreach_norm(grads)))
        if not torch.isfinite(total):
            optimizer.zero_grad()
            return None
        clipped.append((grads, total))
        norms.append(float(total))
    for grads, total in clipped:
        torch._foreach_mul_(grads, torch.clamp(max_grad_norm / (total + 1e-6), max=1.0))
    optimizer.step()
    return norms


def step_policy_and_critic(optimizer: Adam, loss: Tensor, policy, critic, max_grad_norm: float,
                           apart: bool) -> float | None:
    """One optimizer step on a loss of a policy and (optionally, ``critic`` None) its critic, clipped to
    ``max_grad_norm`` together (their global norm) or ``apart`` (each network's own). Returns the norm
    the policy's gradient was clipped against, so that the caller can count the steps where the clip
    scaled the policy's step; None where the step was skipped (``clip_and_step``)."""
    groups = [list(policy.parameters())] + ([list(critic.parameters())] if critic is not None else [])
    if apart:
        norms = clip_apart_and_step(optimizer, loss, groups, max_grad_norm)
        return None if norms is None else norms[0]
    return clip_and_step(optimizer, loss, [p for group in groups for p in group], max_grad_norm)
