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
"""
from __future__ import annotations

from typing import Callable, NamedTuple, Protocol

import numpy as np
import torch
from torch import Tensor, nn

from zenrl.protocol import TrajectoryChunk

from .config import TrainConfig


class EnvInfo(NamedTuple):
    """The facts of an env id that a run needs (``zenrl.actors.envs.env_info`` finds them)."""

    obs_dim: int
    num_actions: int
    reward_threshold: float | None  # the mean return over SOLVE_WINDOW episodes that solves it
    max_episode_steps: int | None  # the time limit; no episode is longer
    obs_low: tuple[float, ...]  # the observation space's bounds, per dimension, finite
    obs_high: tuple[float, ...]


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
        """One update; returns ``loss_*`` terms and named metrics."""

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
    chunks_per_update: Callable[[TrainConfig], int]  # chunks (over all actors) one update needs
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


def mlp(in_dim: int, hidden: tuple[int, ...], out_dim: int, activation=nn.Tanh, out_gain: float = 1.0) -> nn.Sequential:
    """in -> hidden... -> out with orthogonal init (the PPO-implementation-details choice)."""
    layers: list[nn.Module] = []
    sizes = (in_dim, *hidden)
    for a, b in zip(sizes[:-1], sizes[1:]):
        layers += [_orthogonal(nn.Linear(a, b), np.sqrt(2)), activation()]
    layers.append(_orthogonal(nn.Linear(sizes[-1], out_dim), out_gain))
    return nn.Sequential(*layers)


def _orthogonal(layer: nn.Linear, gain: float) -> nn.Linear:
    nn.init.orthogonal_(layer.weight, gain)
    nn.init.zeros_(layer.bias)
    return layer


class ObservationNormalizer(nn.Module):
    """Standardises each observation dimension by the running mean and variance of every observation
    the learner has trained on, clipped to +-10 (SB3's VecNormalize, moved from the environment into
    the network). Acrobot's angular velocities spread over a few rad/s, its cos and sin over one unit;
    a network sees both on one scale, and learns several times faster for it.

    The statistics are buffers, so they travel with the weights: an actor normalises exactly as the
    learner did at that version. Learners call ``update`` after their gradient step, so the step itself
    sees the statistics the data was acted with (with zero lag, pi == mu)."""

    CLIP = 10.0

    def __init__(self, obs_dim: int, enabled: bool = True):
        super().__init__()
        self.enabled = enabled
        self.register_buffer("mean", torch.zeros(obs_dim))
        self.register_buffer("var", torch.ones(obs_dim))
        self.register_buffer("count", torch.zeros(()))
        # 1/sqrt(var + eps), kept beside var: forward() is on every actor step's path, where computing it
        # would cost about as much as the network's first layer.
        self.register_buffer("inv_std", torch.ones(obs_dim))

    @torch.no_grad()
    def update(self, obs: Tensor) -> None:
        """Fold a batch of observations (..., obs_dim) into the statistics (Chan et al.'s parallel update).
        Rows that are not finite are left out, and a batch that would make the statistics overflow is."""
        if not self.enabled:
            return
        batch = obs.reshape(-1, obs.shape[-1]).double()
        batch = batch[torch.isfinite(batch).all(dim=1)]  # a NaN or inf row would poison the statistics for good
        n, total = float(len(batch)), float(self.count)
        if n == 0:
            return
        batch_mean, batch_var = batch.mean(0), batch.var(0, unbiased=False)
        mean, var = self.mean.double(), self.var.double()
        delta = batch_mean - mean
        new_total = total + n
        new_mean = mean + delta * (n / new_total)
        new_var = (var * total + batch_var * n + delta.pow(2) * (total * n / new_total)) / new_total
        if not (torch.isfinite(new_mean.float()).all() and torch.isfinite(new_var.float()).all()):
            return  # finite but huge values (1e30) whose variance overflows float32: keep what we had
        self.mean.copy_(new_mean)
        self.var.copy_(new_var)  # with total == 0 this is the batch's own variance
        self.count.fill_(new_total)
        self.inv_std.copy_(torch.rsqrt(self.var + 1e-8))

    def forward(self, obs: Tensor) -> Tensor:
        if not self.enabled:
            return obs
        return ((obs - self.mean) * self.inv_std).clamp_(-self.CLIP, self.CLIP)


class CategoricalPolicy(nn.Module):
    """A softmax policy over discrete actions, the acting half of every policy-gradient method here."""

    def __init__(self, cfg: TrainConfig, obs_dim: int, num_actions: int):
        super().__init__()
        self.normalizer = ObservationNormalizer(obs_dim, cfg.normalize_obs)
        self.logits_net = mlp(obs_dim, cfg.hidden_sizes, num_actions, out_gain=0.01)

    def distribution(self, obs: Tensor) -> torch.distributions.Categorical:
        return torch.distributions.Categorical(logits=self.logits_net(self.normalizer(obs)))

    @torch.no_grad()
    def act(self, obs: Tensor, env_steps: int = 0, greedy: bool = False,
            generator: torch.Generator | None = None) -> Action:
        # The hot path of every actor step: plain tensor ops, not torch.distributions, whose
        # construction and argument checks cost more than the network itself at this size.
        log_probs = torch.log_softmax(self.logits_net(self.normalizer(obs)), dim=1)
        actions = (log_probs.argmax(dim=1) if greedy else
                   torch.multinomial(log_probs.exp(), 1, generator=generator).squeeze(1))
        return Action(actions, log_probs.gather(1, actions.unsqueeze(1)).squeeze(1))

    @torch.no_grad()
    def describe(self, obs: Tensor) -> dict[str, Tensor]:
        """What the figures draw for a batch of observations: each action's probability, the greedy action."""
        probs = torch.softmax(self.logits_net(self.normalizer(obs)), dim=1)
        return {"probs": probs, "greedy": probs.argmax(dim=1)}


class ValueNet(nn.Module):
    """V(s), the critic of actor-critic methods. It sees observations through the policy's normalizer
    (one set of statistics, updated once)."""

    def __init__(self, cfg: TrainConfig, obs_dim: int, normalizer: ObservationNormalizer):
        super().__init__()
        self.normalizer = normalizer
        self.net = mlp(obs_dim, cfg.hidden_sizes, 1, out_gain=1.0)

    def forward(self, obs: Tensor) -> Tensor:
        return self.net(self.normalizer(obs)).squeeze(-1)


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


class SavesParts:
    """``state_dict``/``load_state_dict`` over the networks and optimisers that ``parts()`` names,
    so a learner's checkpoint is plain state dicts that load with weights_only=True."""

    def state_dict(self) -> dict:
        return save_parts(self.parts())

    def load_state_dict(self, state: dict) -> None:
        load_parts(self.parts(), state)


def save_parts(parts: dict) -> dict:
    """state_dict() of every network and optimiser in ``parts``, under the same names."""
    return {name: part.state_dict() for name, part in parts.items()}


def load_parts(parts: dict, state: dict) -> None:
    for name, part in parts.items():
        part.load_state_dict(state[name])


def adam(parameters, **settings) -> torch.optim.Adam:
    """Adam with its fused CPU kernel: at these network sizes the per-tensor loop of the default
    implementation costs more than the arithmetic (docs/measurements.md)."""
    return torch.optim.Adam(parameters, fused=True, **settings)


def clip_and_step(optimizer: torch.optim.Optimizer, loss: Tensor, parameters, max_grad_norm: float) -> float | None:
    """Backward, clip the global gradient norm, step; returns the norm before clipping.

    A loss or gradient that is not finite skips the step and returns None: one bad sample (a chunk
    that got past validation, an overflow) must never reach the weights, which actors then refuse or
    act on with NaN probabilities. The caller counts the skip (``skipped_updates``)."""
    optimizer.zero_grad(set_to_none=True)
    if not torch.isfinite(loss):
        return None
    loss.backward()
    norm = nn.utils.clip_grad_norm_(parameters, max_grad_norm)
    if not torch.isfinite(norm):
        optimizer.zero_grad(set_to_none=True)
        return None
    optimizer.step()
    return float(norm)
