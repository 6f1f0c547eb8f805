"""REINFORCE: Monte Carlo policy gradient on whole episodes (Williams, 1992), with an entropy bonus,
optional return normalisation and an optional learned value baseline.

Actors act with weights a version or two behind the learner; each step's
gradient is weighted by min(1, pi(a|s) / mu(a|s)) (V-trace's truncated ratio),
which is exactly 1 when there is no lag, so the estimator is then plain REINFORCE.
"""
from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from zenrl.protocol import TrajectoryChunk

from .adam import Adam
from .algorithm import EnvInfo
from .base import SavesParts, as_floats, set_annealed_rates, step_policy_and_critic
from .episodes import Episode, EpisodeAssembler
from .networks import CategoricalPolicy, ValueNet
from .reinforce_config import ReinforceConfig, episodes_share
from .returns import discounted_returns, normalise, truncated_importance_weights


class EpisodeBatch:
    """Episodes laid end to end (flat, L_total rows), each ending in its own episode end; ``pad`` and
    ``unpad`` turn a flat column into a (longest episode, episodes) matrix and back, the layout the
    return computations loop over in time, all episodes at once."""

    def __init__(self, episodes: list[Episode]):
        cat = lambda name: torch.as_tensor(np.concatenate([getattr(e, name) for e in episodes]))  # noqa: E731
        self.obs = cat("obs")
        self.actions = cat("actions")
        self.rewards = cat("rewards").float()
        self.behaviour_logp = cat("behaviour_logp")
        self.versions = cat("policy_version")
        lengths = [len(e.actions) for e in episodes]
        ends = np.cumsum(lengths) - 1
        self.terminated = torch.zeros(len(self.actions), dtype=torch.bool)
        self.truncated = torch.zeros(len(self.actions), dtype=torch.bool)
        for e, end in zip(episodes, ends):
            (self.terminated if e.terminated else self.truncated)[end] = True
        self.final_obs = torch.as_tensor(np.stack([e.final_obs for e in episodes]))
        self.ends = torch.as_tensor(ends)
        self.step_index = torch.as_tensor(np.concatenate([np.arange(n) for n in lengths]))
        self.episode_index = torch.as_tensor(np.repeat(np.arange(len(lengths)), lengths))
        self.padded_shape = (max(lengths), len(lengths))

    def pad(self, flat: Tensor) -> Tensor:
        padded = torch.zeros(self.padded_shape, dtype=flat.dtype)
        padded[self.step_index, self.episode_index] = flat
        return padded

    def unpad(self, padded: Tensor) -> Tensor:
        return padded[self.step_index, self.episode_index]


def centre_by_step(returns: Tensor, step_index: Tensor, leave_one_out: bool = True) -> Tensor:
    """G_t minus a baseline made of the batch's returns at the same step index t.

    With a reward of -1 per step, G_t mostly measures time left: early steps of every episode
    look bad and the last steps of a time-limit cut look good, whatever the actions. A per-step
    baseline removes that and leaves how much better this episode did than the others.

    ``leave_one_out`` (RLOO, Kool et al., 2019): the baseline of episode i is the mean of the *other*
    episodes at step t, G_i - (S_t - G_i) / (N_t - 1) = N_t / (N_t - 1) (G_i - mean_t), which does not
    depend on episode i's actions, so the gradient stays unbiased; it is 0 where only one episode
    reaches step t. Otherwise the baseline is mean_t itself, which includes G_i and so scales the
    gradient by (1 - 1/N_t), to 0 where N_t = 1.
    """
    ones = torch.ones_like(returns)
    counts = torch.zeros(int(step_index.max()) + 1).index_add_(0, step_index, ones)
    means = torch.zeros_like(counts).index_add_(0, step_index, returns) / counts
    centred = returns - means[step_index]
    if leave_one_out:
        n = counts[step_index]
        centred = torch.where(n > 1, centred * n / (n - 1).clamp(min=1.0), torch.zeros_like(centred))
    return centred


# A signal whose std is below this fraction of the returns' scale carries no information. Float32
# rounding of discounted returns near -100 leaves noise of at most 4.6e-5 (5e-7 of them); the least
# real difference, one episode of 32 ending a step before the others' time limit, differs by
# gamma^499 = 0.0066 on each of its steps (a std of 1.2e-3, 1.2e-5 of them).
NO_INFORMATION = 2e-6


def scaled_or_silent(signal: Tensor, returns: Tensor) -> Tensor:
    """``signal`` over its std, or all zeros when its spread is rounding noise next to the returns
    themselves: a batch whose episodes were all cut at the time limit has equal returns, and scaling
    the float32 noise of their differences to unit variance would make a full-size random step."""
    scale = signal.std() if len(signal) > 1 else torch.zeros(())
    if not scale > NO_INFORMATION * returns.abs().mean().clamp(min=1.0):
        return torch.zeros_like(signal)
    return signal / scale


def policy_signal(batch: EpisodeBatch, returns: Tensor, values: Tensor | None, cfg: ReinforceConfig) -> Tensor:
    """What each step's log-probability is weighted by: the return, less the critic's V(s) when there is
    one (``values``), then normalised as --normalize-returns and --step-baseline say."""
    if values is None and cfg.normalize_returns:
        return scaled_or_silent(centre_by_step(returns, batch.step_index, cfg.step_baseline == "leave_one_out"),
                                returns)
    signal = returns if values is None else returns - values.detach()
    return normalise(signal) if cfg.normalize_returns else signal


def reinforce_loss(policy: CategoricalPolicy, critic: ValueNet | None, batch: EpisodeBatch, returns: Tensor,
                   cfg: ReinforceConfig) -> dict[str, Tensor]:
    dist = policy.distribution(batch.obs)
    logp = dist.log_prob(batch.actions)
    weights = truncated_importance_weights(logp, batch.behaviour_logp)
    losses: dict[str, Tensor] = {}
    values = None
    if critic is not None:
        values = critic(batch.obs)
        losses["loss_value"] = 0.5 * (weights * critic.scaled_error(values, returns).pow(2)).mean()
    signal = policy_signal(batch, returns, values, cfg)
    entropy = dist.entropy().mean()
    losses["loss_policy"] = -(weights * signal * logp).mean()
    losses["loss_entropy"] = -cfg.ent_coef * entropy
    losses["entropy"] = entropy.detach()
    losses["importance_weight"] = weights.mean()
    return losses


class ReinforceUpdater(SavesParts):
    """Batches of a share of episodes from each actor (``episodes_share``, ``batch_actors``), one update each.

    A batch whose episodes carry no information is not stepped on: without a critic, when the policy's
    signal (``policy_signal``) is zero at every step. That is a batch whose returns do not differ at any
    step once the per-step baseline is taken (beyond float32 rounding: ``scaled_or_silent``), as when
    every episode ran into the time limit with the same rewards, so no action did better than another.
    What is left of its loss is the entropy bonus, and Adam, whose step is as large as its momentum
    and not as the gradient, would replay the last informative update's direction: the networks'
    parameters and the optimiser's state stay exactly as they were, and the batch is counted in
    ``skipped_updates`` and in the ``silent_batches`` metric. Its observations are still folded into
    the normaliser's statistics, which do not depend on returns (and the weights go out, since they
    carry the statistics): otherwise a policy that only times out would keep the statistics it started
    with, act as it did, and time out again. With --baseline value a batch always trains the critic,
    so it is never silent."""

    metric_names = ("loss_policy", "loss_value", "loss_entropy", "entropy", "importance_weight", "policy_lag",
                    "episode_return_mean", "silent_batches", "clipped_steps", "actor_lr")
    counters = ("env_steps_learned",)

    def __init__(self, cfg: ReinforceConfig, env: EnvInfo):
        self.cfg = cfg
        self.policy = CategoricalPolicy(cfg, env.obs_dim, env.num_actions)
        self.critic = (ValueNet(cfg, env.obs_dim, self.policy.normalizer, cfg.value_norm) if cfg.baseline == "value"
                       else None)
        groups = [{"params": self.policy.parameters(), "lr": cfg.actor_lr}]
        if self.critic is not None:
            groups.append({"params": self.critic.parameters(), "lr": cfg.critic_lr})
        self.optimizer = Adam(groups)
        # One open episode per env of every actor, twice over for actors that join or restart; no
        # episode outlasts the env's time limit.
        self.episodes = EpisodeAssembler(cfg.max_policy_lag, max_open=max(256, 2 * cfg.actors * cfg.envs_per_actor),
                                         max_length=env.max_episode_steps)
        self.share = episodes_share(cfg.episodes_per_update, cfg.actors)
        self.version = 0
        self.weights_due = False
        self.skipped_updates = 0  # updates not stepped: a loss or gradient not finite, or a silent batch
        self.silent_batches = 0
        self.env_steps_learned = 0  # in the batches of every update so far: what --anneal-lr counts

    def observe(self, chunk: TrajectoryChunk, version: int) -> int:
        self.version = version
        return self.episodes.add(chunk, version)

    def batch_actors(self, stalled: bool = False) -> list[int]:
        """The actors whose share (``self.share`` episodes: ``episodes_share``) goes into the next batch; []
        while the batch waits.

        A share from each actor, as on-policy chunk batches take (algorithm.chunks_per_batch): all the actors'
        envs run an episode at once, and a batch of the first episodes to end, from any actor, would be
        the fastest actor's, leaving a slower one's to age through several updates toward the lag limit.
        So the batch waits until ``--actors`` actors each have a share. It does not wait for an actor that
        is gone (or restarting, or less than half as fast as another) beyond the env steps another takes
        to finish a second share: once one actor has two, the batch is the shares of those that have
        one, and the others' episodes wait for the next. ``stalled`` (no data for a while) takes the
        shares there are at once."""
        share = self.share
        waiting = self.episodes.complete_by_actor()
        full = sorted(actor for actor, count in waiting.items() if count >= share)
        if len(full) >= self.cfg.actors or (full and (stalled or max(waiting.values()) >= 2 * share)):
            return full
        return []

    def ready(self, stalled: bool = False) -> bool:
        return bool(self.batch_actors(stalled))

    @property
    def holding(self) -> int:
        """Open episodes are not waiting on the learner but on the actor, so they do not count: an actor
        must be free to finish them. Only a batch ready for an update holds the actor back."""
        return int(self.ready())

    def update(self) -> dict[str, float]:
        cfg = self.cfg
        # ready() or ready(stalled=True) said there is a batch; either way it is the full shares there are
        episodes = self.episodes.take_shares(self.share, self.batch_actors(stalled=True))
        batch = EpisodeBatch(episodes)
        truncation_values = None
        if self.critic is not None:  # a cut episode's tail is worth V(final obs), not 0
            with torch.no_grad():
                truncation_values = torch.zeros(len(batch.actions))
                truncation_values[batch.ends] = self.critic(batch.final_obs)
        # Over (longest episode, episodes), not one long column: the loop runs once per step of the
        # longest episode (500 at most), not once per step of the batch.
        returns = batch.unpad(discounted_returns(
            batch.pad(batch.rewards), batch.pad(batch.terminated), batch.pad(batch.truncated), cfg.gamma,
            None if truncation_values is None else batch.pad(truncation_values)))
        metrics = {"policy_lag": float((self.version - batch.versions).float().mean()),
                   "episode_return_mean": float(np.mean([e.rewards.sum() for e in episodes]))}
        if self.critic is None and not policy_signal(batch, returns, None, cfg).any():
            self.skipped_updates += 1
            self.silent_batches += 1
        else:
            if cfg.anneal_lr:  # here, not before: a silent batch leaves the optimizer's state as it was
                rates = (cfg.actor_lr, cfg.critic_lr) if self.critic is not None else (cfg.actor_lr,)
                set_annealed_rates(self.optimizer, self.env_steps_learned, cfg.steps, *rates)
            if self.critic is not None:
                self.critic.fit_targets(returns)
            losses = reinforce_loss(self.policy, self.critic, batch, returns, cfg)
            norm = step_policy_and_critic(self.optimizer, sum(v for k, v in losses.items() if k.startswith("loss_")),
                                          self.policy, self.critic, cfg.max_grad_norm, cfg.clip_apart)
            if norm is None:
                self.skipped_updates += 1
            metrics["clipped_steps"] = float(norm is not None and norm > cfg.max_grad_norm)
            metrics.update(as_floats(losses))
        self.env_steps_learned += len(batch.actions)  # a silent batch's steps count: they spent budget
        self.policy.normalizer.update(batch.obs)
        self.weights_due = True
        return {**metrics, "silent_batches": float(self.silent_batches),
                "actor_lr": self.optimizer.param_groups[0]["lr"]}

    def parts(self) -> dict:
        parts = {"policy": self.policy, "optimizer": self.optimizer}
        return parts if self.critic is None else {**parts, "critic": self.critic}
