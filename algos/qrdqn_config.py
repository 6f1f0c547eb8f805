"""QR-DQN's hyperparameters and their flags: DQN's, and the number of quantiles (no torch: the command
line's parser reads them)."""
from __future__ import annotations

from dataclasses import dataclass

from .config import with_default
from .dqn_config import DQNConfig
from .fields import option, positive
from .memory import FLOAT_BYTES, NETWORK_COPIES

MOST_QUANTILES = 1000  # what an actor builds at most: a head of 1,000 outputs per action at the widest --hidden
PAIRWISE_TENSORS = 6  # (B, N, N) tensors of one loss: the comparison, weights, Huber, product and two gradients


@dataclass
class QRDQNConfig(DQNConfig):
    algo: str = with_default("algo", "qrdqn")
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
