"""PPO: the clipped surrogate objective on GAE advantages (Schulman et al., 2017).

With several actors, data arrives acted by weights an update or two old. The
clip is therefore taken against the *proximal* policy, the learner's own at the
start of the update, and the lag between it and the behaviour policy that acted
is corrected by the importance weight pi_prox/mu (decoupled PPO, Hilton et al.
2022, "Batch size-invariance for policy optimization"). Clipping against the
behaviour policy instead would clip stale samples from the first epoch and learn
less from them. Without lag the two policies are the same weights, the weight
is 1, and this is the PPO of Schulman et al.
"""
from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor

from zenrl.protocol import spans

from .adam import Adam
from .algorithm import EnvInfo
from .base import ChunkBatchLearning, Interruptible, SavesParts, StepMeans, set_annealed_rates, step_policy_and_critic
from .networks import CategoricalPolicy, ValueNet
from .ppo_config import PPOConfig
from .returns import gae, normalise, truncated_importance_weights
from .rollout import Rollout

# The lag weight pi_prox/mu is not truncated at 1: min(1, w) takes weight from exactly the actions the
# last update made more likely, so it pulls the estimate back toward mu's. Its expectation under mu is
# 1 at any lag. The cap is a guard for numerical stability only, as Hilton et al.'s reference caps
# pi_theta/mu at 100: an action mu chose with a probability near 0 that pi_prox now favours would
# otherwise carry the weight of hundreds of samples. It binds only where mu gave the action under a hundredth
# of pi_prox's probability.
LAG_WEIGHT_CAP = 100.0


class PPOMinibatch(NamedTuple):
    """Flattened samples with their fixed advantage and return targets."""

    obs: Tensor  # (B, D)
    actions: Tensor  # (B,)
    proximal_logp: Tensor  # (B,) log pi_prox(a|s), the learner's policy at the update's start
    lag_weights: Tensor  # (B,) pi_prox / mu (capped at LAG_WEIGHT_CAP), for the lag behind the policy mu that acted
    advantages: Tensor  # (B,) in discounted return; the policy loss takes them through critic.scaled_advantages
    returns: Tensor  # (B,)

    def rows(self, index: Tensor) -> "PPOMinibatch":
        return PPOMinibatch(*(field[index] for field in self))


def ppo_loss(policy: CategoricalPolicy, critic: ValueNet, batch: PPOMinibatch, cfg: PPOConfig) -> dict[str, Tensor]:
    dist = policy.distribution(batch.obs)
    logp = dist.log_prob(batch.actions)
    log_ratio = logp - batch.proximal_logp
    ratio = log_ratio.exp()
    adv = critic.scaled_advantages(batch.advantages)
    adv = normalise(adv) if cfg.norm_adv else adv
    surrogate = batch.lag_weights * torch.min(ratio * adv, ratio.clamp(1 - cfg.clip_eps, 1 + cfg.clip_eps) * adv)
    entropy = dist.entropy().mean()
    value_error = critic.scaled_error(critic(batch.obs), batch.returns)
    with torch.no_grad():
        approx_kl = ((ratio - 1) - log_ratio).mean()  # the low-variance estimator k3
        clip_fraction = ((ratio - 1).abs() > cfg.clip_eps).float().mean()
    return {
        "loss_policy": -surrogate.mean(),
        "loss_value": cfg.vf_coef * 0.5 * value_error.pow(2).mean(),
        "loss_entropy": -cfg.ent_coef * entropy,
        "entropy": entropy.detach(),
        "approx_kl": approx_kl,
        "clip_fraction": clip_fraction,
        "lag_weight": batch.lag_weights.mean(),
    }


class PPOUpdater(ChunkBatchLearning, SavesParts, Interruptible):
    metric_names = ("loss_policy", "loss_value", "loss_entropy", "entropy", "approx_kl", "clip_fraction",
                    "lag_weight", "value_mean", "policy_lag", "clipped_steps", "actor_lr")
    counters = ("env_steps_learned",)

    def __init__(self, cfg: PPOConfig, env: EnvInfo):
        self.cfg = cfg
        self.policy = CategoricalPolicy(cfg, env.obs_dim, env.num_actions)
        self.critic = ValueNet(cfg, env.obs_dim, self.policy.normalizer, cfg.value_norm)
        self.optimizer = Adam([
            {"params": self.policy.parameters(), "lr": cfg.actor_lr},
            {"params": self.critic.parameters(), "lr": cfg.critic_lr},
        ], eps=1e-5)
        self.start_batches(cfg)

    def update(self) -> dict[str, float]:
        cfg = self.cfg
        rollout = self.rollouts.take()
        if cfg.anneal_lr:
            set_annealed_rates(self.optimizer, self.env_steps_learned, cfg.steps, cfg.actor_lr, cfg.critic_lr)
        self.env_steps_learned += rollout.num_steps
        batch = self._flatten_with_advantages(rollout)
        self.critic.fit_targets(batch.returns)
        means = StepMeans()
        steps = clipped = 0
        for _ in range(cfg.epochs):
            if self.interrupted():
                break
            order = torch.randperm(rollout.num_steps)
            for start in range(0, rollout.num_steps, cfg.minibatch_size):
                if self.interrupted():  # a stop: the update ends with the steps it has taken
                    break
                with spans.span("gradient step"):
                    losses = ppo_loss(self.policy, self.critic, batch.rows(order[start:start + cfg.minibatch_size]),
                                      cfg)
                    total = sum(v for k, v in losses.items() if k.startswith("loss_"))
                    norm = step_policy_and_critic(self.optimizer, total, self.policy, self.critic, cfg.max_grad_norm,
                                                  cfg.clip_apart)
                if norm is None:
                    self.skipped_updates += 1
                    continue
                clipped += norm > cfg.max_grad_norm
                means.add(losses)
                steps += 1
        self.policy.normalizer.update(rollout.obs)
        self.weights_due = True
        metrics = means.means()  # over the steps taken
        metrics["value_mean"] = float((batch.returns - batch.advantages).mean())  # V(s) as the data was acted
        metrics["policy_lag"] = float(rollout.policy_lag.mean())
        metrics["clipped_steps"] = clipped / max(steps, 1)
        metrics["actor_lr"] = self.optimizer.param_groups[0]["lr"]
        return metrics

    def _flatten_with_advantages(self, r: Rollout) -> PPOMinibatch:
        steps, envs = r.actions.shape
        with torch.no_grad():
            values = self.critic(r.obs)
            next_values = self.critic(r.next_obs)
            advantages, returns = gae(self.critic.clip_rewards(r.rewards), values, next_values, r.terminated,
                                      r.truncated, self.cfg.gamma, self.cfg.gae_lambda)
            proximal_logp = self.policy.distribution(r.obs).log_prob(r.actions)
            lag_weights = truncated_importance_weights(proximal_logp, r.behaviour_logp, clip=LAG_WEIGHT_CAP)
        flat = steps * envs
        return PPOMinibatch(r.obs.reshape(flat, -1), r.actions.reshape(flat), proximal_logp.reshape(flat),
                            lag_weights.reshape(flat), advantages.reshape(flat), returns.reshape(flat))

    def parts(self) -> dict:
        return {"policy": self.policy, "critic": self.critic, "optimizer": self.optimizer}
