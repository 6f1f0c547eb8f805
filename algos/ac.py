"""Vanilla actor-critic: a TD(0) critic, and the TD error as the advantage of a policy-gradient step
(Sutton & Barto, ch. 13.5), on batches of chunks from many environments.

``--n-step`` > 1 swaps the one-step target for an n-step one. Steps acted by
older weights are weighted by min(1, pi/mu), exactly 1 without lag.
"""
from __future__ import annotations

import torch
from torch import Tensor

from zenrl.protocol import spans

from .ac_config import ACConfig
from .adam import Adam
from .algorithm import EnvInfo
from .base import ChunkBatchLearning, SavesParts, as_floats, clip_and_step, set_annealed_rates
from .networks import CategoricalPolicy, EntropyCoefficient, ValueNet
from .returns import n_step_targets, normalise, truncated_importance_weights
from .rollout import Rollout


def td_targets(critic: ValueNet, r: Rollout, cfg: ACConfig) -> Tensor:
    with torch.no_grad():
        return n_step_targets(critic.clip_rewards(r.rewards), critic(r.next_obs), r.terminated, r.truncated,
                              cfg.gamma, cfg.n_step)


def ac_loss(policy: CategoricalPolicy, critic: ValueNet, r: Rollout, targets: Tensor, ent_coef: float | Tensor,
            cfg: ACConfig) -> dict[str, Tensor]:
    values = critic(r.obs)
    td_error = (targets - values).detach()
    advantage = critic.scaled_advantages(td_error)
    advantage = normalise(advantage) if cfg.norm_adv else advantage
    dist = policy.distribution(r.obs)
    logp = dist.log_prob(r.actions)
    weights = truncated_importance_weights(logp, r.behaviour_logp)
    entropy = dist.entropy().mean()
    return {
        "loss_policy": -(weights * advantage * logp).mean(),
        "loss_entropy": -ent_coef * entropy,
        "loss_value": 0.5 * (weights * critic.scaled_error(values, targets).pow(2)).mean(),
        "entropy": entropy.detach(),
        "td_error": td_error.abs().mean(),
        "value_mean": values.detach().mean(),
        "importance_weight": weights.mean(),
    }


class ACUpdater(ChunkBatchLearning, SavesParts):
    metric_names = ("loss_policy", "loss_entropy", "loss_value", "entropy", "td_error", "value_mean",
                    "importance_weight", "policy_lag", "actor_lr")
    counters = ("env_steps_learned",)

    def __init__(self, cfg: ACConfig, env: EnvInfo):
        self.cfg = cfg
        self.policy = CategoricalPolicy(cfg, env.obs_dim, env.num_actions)
        self.critic = ValueNet(cfg, env.obs_dim, self.policy.normalizer, cfg.value_norm)
        self.actor_optimizer = Adam(self.policy.parameters(), lr=cfg.actor_lr)
        self.critic_optimizer = Adam(self.critic.parameters(), lr=cfg.critic_lr)
        self.entropy_coef = None
        if cfg.target_entropy:
            self.entropy_coef = EntropyCoefficient(cfg.ent_coef, cfg.target_entropy)
            self.entropy_optimizer = Adam(self.entropy_coef.parameters(), lr=cfg.actor_lr)
            self.metric_names = (*ACUpdater.metric_names, "ent_coef")
        self.start_batches(cfg)

    def update(self) -> dict[str, float]:
        cfg = self.cfg
        rollout = self.rollouts.take()
        if cfg.anneal_lr:
            set_annealed_rates(self.actor_optimizer, self.env_steps_learned, cfg.steps, cfg.actor_lr)
            set_annealed_rates(self.critic_optimizer, self.env_steps_learned, cfg.steps, cfg.critic_lr)
        self.env_steps_learned += rollout.num_steps
        targets = td_targets(self.critic, rollout, cfg)
        self.critic.fit_targets(targets)
        ent_coef = cfg.ent_coef if self.entropy_coef is None else self.entropy_coef().detach()
        with spans.span("gradient step"):  # the policy's and the critic's (and the entropy weight's)
            losses = ac_loss(self.policy, self.critic, rollout, targets, ent_coef, cfg)
            steps = (clip_and_step(self.actor_optimizer, losses["loss_policy"] + losses["loss_entropy"],
                                   self.policy.parameters(), cfg.max_grad_norm),
                     clip_and_step(self.critic_optimizer, losses["loss_value"], self.critic.parameters(),
                                   cfg.max_grad_norm))
            if self.entropy_coef is not None:
                steps += (clip_and_step(self.entropy_optimizer, self.entropy_coef.loss(losses["entropy"]),
                                        self.entropy_coef.parameters(), cfg.max_grad_norm),)
        self.skipped_updates += sum(norm is None for norm in steps)
        self.policy.normalizer.update(rollout.obs)
        self.weights_due = True
        metrics = as_floats(losses)
        metrics["policy_lag"] = float(rollout.policy_lag.mean())
        metrics["actor_lr"] = self.actor_optimizer.param_groups[0]["lr"]
        if self.entropy_coef is not None:
            metrics["ent_coef"] = float(ent_coef)  # the weight this update's policy step took
        return metrics

    def parts(self) -> dict:
        parts = {"policy": self.policy, "critic": self.critic, "actor_optimizer": self.actor_optimizer,
                 "critic_optimizer": self.critic_optimizer}
        if self.entropy_coef is not None:
            parts.update(entropy_coef=self.entropy_coef, entropy_optimizer=self.entropy_optimizer)
        return parts
