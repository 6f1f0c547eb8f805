"""QR-DQN: DQN that learns N quantiles of each action's return instead of its mean (Dabney et al., 2018,
"Distributional Reinforcement Learning with Quantile Regression").

Each quantile i sits at the fraction tau_i = (2i - 1) / 2N and is regressed on every quantile of the
target distribution with the quantile Huber loss (kappa = 1). The target distribution is the n-step
return plus gamma^m times the target network's quantiles of the next action, which the online
network's mean chooses (Double DQN) unless --no-double-dqn. Q(s, a), what acting and the maps use, is
the quantiles' mean. Replay, n-step windows across chunks, the target network, the epsilon schedule
and the learning-rate schedule are DQN's (dqn.py)."""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from .dqn import DQNUpdater, QPolicy
from .qrdqn_config import QRDQNConfig
from .replay import Transitions
from .returns import double_dqn_targets

KAPPA = 1.0  # the Huber loss's threshold: quadratic within 1 of the target, linear beyond


class QuantilePolicy(QPolicy):
    """QR-DQN's acting half: N quantiles of each action's return, at the fractions tau_i = (2i - 1) / 2N.
    Q(s, a) is their mean, and acting on it is QPolicy's (epsilon-greedy on the same schedule)."""

    def __init__(self, cfg: QRDQNConfig, obs_dim: int, num_actions: int):
        super().__init__(cfg, obs_dim, num_actions, outputs_per_action=cfg.n_quantiles)
        self.n_quantiles = cfg.n_quantiles

    def quantiles(self, obs: Tensor) -> Tensor:
        """(B, A, N): the N quantiles of each action's return."""
        return self.q_net(self.normalizer(obs)).view(len(obs), self.num_actions, self.n_quantiles)

    def forward(self, obs: Tensor) -> Tensor:
        return self.quantiles(obs).mean(dim=2)

    @torch.no_grad()
    def describe(self, obs: Tensor) -> dict[str, Tensor]:
        """QPolicy's maps, with Q as the quantiles' mean, and ``return_std``: the standard deviation of the
        greedy action's return distribution (its N quantiles, each of probability 1 / N)."""
        quantiles = self.quantiles(obs)
        q = quantiles.mean(dim=2)
        greedy = q.argmax(dim=1)
        chosen = quantiles[torch.arange(len(obs)), greedy]
        return {"q": q, "value": q.max(dim=1).values, "greedy": greedy,
                "return_std": chosen.std(dim=1, unbiased=False)}


def quantile_fractions(n: int) -> Tensor:
    """(N,) tau_i = (2i - 1) / 2N for i = 1..N: the midpoints of N equal slices of [0, 1]."""
    return (2 * torch.arange(1, n + 1, dtype=torch.float32) - 1) / (2 * n)


def quantile_huber_loss(quantiles: Tensor, targets: Tensor, kappa: float = KAPPA) -> Tensor:
    """The quantile Huber loss of ``quantiles`` (B, N), at the fractions ``quantile_fractions(N)``,
    against ``targets`` (B, N'), samples of the target distribution:

        mean over b of  sum over i of  mean over j of  |tau_i - 1{u < 0}| * Huber_kappa(u) / kappa,

    with u = targets[b, j] - quantiles[b, i]. Below the target (u > 0) a quantile is pulled up with
    weight tau_i, above it down with 1 - tau_i, so quantile i settles where a fraction tau_i of the
    targets lies below it."""
    (batch, n), targets_each = quantiles.shape, targets.shape[1]
    pairs = (batch, n, targets_each)  # [b, i, j]: quantile i against target j
    with torch.no_grad():  # the weights are constants
        below = targets.unsqueeze(1) < quantiles.unsqueeze(2)  # u < 0
        weight = (quantile_fractions(n).to(quantiles.dtype).view(1, -1, 1) - below.to(quantiles.dtype)).abs()
    # torch's fused Huber: 0.5 u^2 within kappa, kappa * (|u| - kappa / 2) beyond
    huber = F.huber_loss(quantiles.unsqueeze(2).expand(pairs), targets.unsqueeze(1).expand(pairs), reduction="none",
                         delta=kappa)
    return (weight * huber).sum() / (kappa * batch * targets_each)


def quantile_targets(online: QuantilePolicy, target: QuantilePolicy, batch: Transitions, cfg: QRDQNConfig) -> Tensor:
    """(B, N) target quantiles: G + gamma^m * (1 - terminated) * the target network's quantiles of
    s_{t+m} for the action with the best mean, by the online network (Double DQN) or the target's."""
    next_quantiles = target.quantiles(batch.next_obs)
    next_q = online(batch.next_obs) if cfg.double_dqn else next_quantiles.mean(dim=2)
    return double_dqn_targets(batch.returns, batch.terminated, next_q, next_quantiles, batch.discount)


def qrdqn_loss(q: QuantilePolicy, target: QuantilePolicy, batch: Transitions, cfg: QRDQNConfig) -> dict[str, Tensor]:
    quantiles = q.quantiles(batch.obs)  # (B, A, N)
    taken = quantiles.gather(1, batch.actions.view(-1, 1, 1).expand(-1, 1, quantiles.shape[2])).squeeze(1)
    with torch.no_grad():  # outside the graph: backward then runs over the batch's s only
        targets = quantile_targets(q, target, batch, cfg)
    detached = taken.detach()
    return {"loss_quantile": quantile_huber_loss(taken, targets), "q_mean": detached.mean(),
            "return_std": detached.std(dim=1, unbiased=False).mean()}


class QRDQNUpdater(DQNUpdater):
    metric_names = ("loss_quantile", "q_mean", "return_std", "epsilon", "lr", "gradient_steps", "replay_size")
    loss_terms = ("loss_quantile", "q_mean", "return_std")
    network = QuantilePolicy
    loss = staticmethod(qrdqn_loss)
