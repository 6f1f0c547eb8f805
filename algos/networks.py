"""The networks the algorithms share: the softmax policy, the critic, the entropy coefficient, the observation
normalizer and the MLP they are built of. An algorithm's own acting half (DQN's Q network) is in its file."""
from __future__ import annotations

import numpy as np
import torch
from torch import Tensor, nn

from .algorithm import Action
from .config import TrainConfig
from .running_stats import ReturnScale, folded_moments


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
        if len(batch) == 0:
            return
        new_mean, new_var, new_total = folded_moments(self.mean.double(), self.var.double(), float(self.count), batch)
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
        # Without argument checks, which cost more than log_prob itself here: the logits are this network's
        # and the actions passed the decoder's bounds check (an action out of range still fails in gather).
        return torch.distributions.Categorical(logits=self.logits_net(self.normalizer(obs)), validate_args=False)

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
    """V(s), the critic of actor-critic methods, in discounted return. It sees observations through the
    policy's normalizer (one set of statistics, updated once).

    ``value_norm`` (a choice of algos/value_norm.py) says on what scale the network learns. V(s), as the
    learner bootstraps from it and as metrics, maps and checkpoints show it, is in discounted return with
    each of them; the loss is on ``scaled_error``, the error in units of the network's output (``unit``),
    so that the critic's gradient is on its targets' scale whatever the returns' scale:

    * ``none``: V(s) = net(s), in discounted return (the unit is 1).
    * ``popart`` (PopArt, van Hasselt et al. 2016, "Learning values across many orders of magnitude"):
      V(s) = std x net(s) + mean, the targets' running mean and standard deviation. A learner calls
      ``fit_targets`` with each batch's targets before its step (their statistics move by
      ``POPART_RATE`` of the way to the batch's, the first batch's taken whole), which rescales the
      output layer so that V(s) is what it was.
    * ``scale``: V(s) = S x net(s), a fixed S = 1 / (1 - gamma), the returns' bound with a reward of -1
      a step (100 at gamma 0.99). Nothing to fit: the critic's gradient is on the targets' scale from
      the first update.
    * ``returns``: the rewards are learnt in units of c, a running estimate of the discounted return's
      standard deviation (``ReturnScale``, kept in ``return_scale``; SB3's VecNormalize with
      norm_reward=True): V(s) = c x net(s), the loss in units of c, the policy's advantages in units of
      c (``scaled_advantages``) and each reward clipped to +-10 c (``clip_rewards``). That is SB3's
      training on the rewards r / c clipped to +-10, with every value it shows multiplied back by c:
      net(s) is SB3's value, and as c moves V(s) moves with it (nothing rescales the output layer).
      The learner folds every chunk's rewards into ``return_scale`` as it arrives."""

    POPART_RATE = 0.03  # of the way from the statistics to each batch's: about the last 30 updates count

    def __init__(self, cfg: TrainConfig, obs_dim: int, normalizer: ObservationNormalizer, value_norm: str):
        super().__init__()
        self.normalizer = normalizer
        self.net = mlp(obs_dim, cfg.hidden_sizes, 1, out_gain=1.0)
        self.value_norm = value_norm
        self.popart = self.value_norm == "popart"
        if self.popart:  # buffers: they travel with the critic's state in checkpoints
            self.register_buffer("target_mean", torch.zeros(()))
            self.register_buffer("target_square", torch.ones(()))  # running mean of the squared targets
            self.register_buffer("target_std", torch.ones(()))
            self.register_buffer("target_batches", torch.zeros(()))
        self.fixed_scale = 1.0 / (1.0 - cfg.gamma) if self.value_norm == "scale" else None
        self.return_scale = ReturnScale(cfg.gamma) if self.value_norm == "returns" else None

    def unit(self) -> Tensor | float:
        """The discounted return one unit of net(s) stands for."""
        if self.popart:
            return self.target_std
        if self.return_scale is not None:
            return self.return_scale.scale()
        return 1.0 if self.fixed_scale is None else self.fixed_scale

    def forward(self, obs: Tensor) -> Tensor:
        out = self.net(self.normalizer(obs)).squeeze(-1)
        if self.popart:
            return out * self.target_std + self.target_mean
        return out if self.value_norm == "none" else out * self.unit()

    def scaled_error(self, values: Tensor, targets: Tensor) -> Tensor:
        """values - targets, in units of net(s) (``unit``)."""
        return values - targets if self.value_norm == "none" else (values - targets) / self.unit()

    def clip_rewards(self, rewards: Tensor) -> Tensor:
        """The rewards as the update learns them: clipped to +-10 return scales with ``returns``, as they
        come otherwise."""
        return rewards if self.return_scale is None else self.return_scale.clip(rewards)

    def scaled_advantages(self, advantages: Tensor) -> Tensor:
        """The policy's advantages in the units the rewards are learnt in: of the return scale with
        ``returns``, of discounted return otherwise."""
        return advantages if self.return_scale is None else advantages / self.return_scale.scale()

    @torch.no_grad()
    def fit_targets(self, targets: Tensor) -> None:
        """PopArt's two halves: move the statistics toward ``targets``' (ART), then rescale the output
        layer so that every V(s) stays as it was (POP). Nothing without PopArt; non-finite targets are
        left out, as the learner's step skips them."""
        if not self.popart:
            return
        targets = targets[torch.isfinite(targets)]
        if len(targets) == 0:
            return
        rate = 1.0 if self.target_batches == 0 else self.POPART_RATE
        old_mean, old_std = self.target_mean.clone(), self.target_std.clone()
        self.target_mean.lerp_(targets.mean(), rate)
        self.target_square.lerp_(targets.pow(2).mean(), rate)
        self.target_std.copy_((self.target_square - self.target_mean.pow(2)).clamp(min=1e-4).sqrt())
        self.target_batches += 1
        out = self.net[-1]
        out.weight.mul_(old_std / self.target_std)
        out.bias.copy_((old_std * out.bias + old_mean - self.target_mean) / self.target_std)


class EntropyCoefficient(nn.Module):
    """The entropy bonus's weight, adapted toward a target entropy as discrete SAC adapts its temperature
    (Christodoulou 2019): its loss log(coef) x (entropy - target) raises it while the policy's entropy
    is below the target and lowers it above, so the policy keeps about ``target`` nats of randomness
    and its greedy action stays penalised where the stochastic policy leans on that randomness."""

    def __init__(self, initial: float, target: float):
        super().__init__()
        self.target = target
        self.log_coef = nn.Parameter(torch.tensor(float(np.log(initial))))

    def forward(self) -> Tensor:
        return self.log_coef.exp()

    def loss(self, entropy: Tensor) -> Tensor:
        return self.log_coef * (entropy.detach() - self.target)
