"""QR-DQN: DQN that learns N quantiles of each action's return instead of its mean (Dabney et al., 2018,
"Distributional Reinforcement Learning with Quantile Regression").

Each quantile i sits at the fraction tau_i = (2i - 1) / 2N and is regressed on every quantile of the
target distribution with the quantile Huber loss (kappa = 1). The target distribution is the n-step
return plus gamma^m times the target network's quantiles of the next action, which the online
network's mean chooses (Double DQN) unless --no-double-dqn. Q(s, a), what acting and the maps use, is
the quantiles' mean. Replay, n-step windows across chunks, the target network, the epsilon schedule
and the learning-rate schedule are DQN's (dqn.py)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from .base import Algorithm
from .config import FLOAT_BYTES, NETWORK_COPIES, option, positive
from .dqn import DQNConfig, DQNLearner
from .lazy import lazy_import
from .replay import Transitions
from .returns import double_dqn_targets

if TYPE_CHECKING:
    from torch import Tensor

    from .networks import QuantilePolicy

torch = lazy_import("torch")
F = lazy_import("torch.nn.functional")
networks = lazy_import("zenrl.algos.networks")

KAPPA = 1.0  # the Huber loss's threshold: quadratic within 1 of the target, linear beyond
MOST_QUANTILES = 1000  # what an actor builds at most: a head of 1,000 outputs per action at the widest --hidden
PAIRWISE_TENSORS = 6  # (B, N, N) tensors of one loss: the comparison, weights, Huber, product and two gradients


@dataclass
class QRDQNConfig(DQNConfig):
    algo: str = option("qrdqn", "algorithm to train")
    n_quantiles: int = option(25, "quantiles of each action's return the network learns (N), at the fractions "
                                  "(2i - 1) / 2N; rl-baselines3-zoo's QR-DQN uses 25 on Acrobot-v1",
                              positive, most=MOST_QUANTILES)

    def memory_needs(self, env, actors_here: bool = True) -> list[tuple[str, int]]:
        """DQN's, and the quantile head's weights (N outputs per action) and the loss's N x N
        differences of each sampled transition."""
        head = (self.hidden_sizes[-1] + 1) * env.num_actions * (self.n_quantiles - 1)
        copies = NETWORK_COPIES + (self.actors if actors_here else 0)
        pairwise = PAIRWISE_TENSORS * self.batch_size * self.n_quantiles ** 2
        return [*super().memory_needs(env, actors_here),
                (f"--n-quantiles {self.n_quantiles} with --batch-size {self.batch_size}",
                 FLOAT_BYTES * (head * copies + pairwise))]


def quantile_policy(cfg: QRDQNConfig, obs_dim: int, num_actions: int) -> QuantilePolicy:
    """The acting half: N quantiles of each action's return, epsilon-greedy on their mean
    (``networks.QuantilePolicy``, loaded with torch when one is built)."""
    return networks.QuantilePolicy(cfg, obs_dim, num_actions)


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


class QRDQNLearner(DQNLearner):
    metric_names = ("loss_quantile", "q_mean", "return_std", "epsilon", "lr", "gradient_steps", "replay_size")
    loss_terms = ("loss_quantile", "q_mean", "return_std")
    network = staticmethod(quantile_policy)
    loss = staticmethod(qrdqn_loss)


ALGORITHM = Algorithm(
    name="qrdqn",
    config=QRDQNConfig,
    make_policy=quantile_policy,
    make_learner=QRDQNLearner,
    chunks_per_update=lambda cfg: 1,
    summary="QR-DQN: DQN's replay, exploration, target network and 3-step targets, learning N quantiles of "
            "each action's return with the quantile Huber loss",
    headline_metrics=(("epsilon", "eps"),),
    count_metrics=("gradient_steps", "replay_size"),
)
