"""Actor-critic's hyperparameters and their flags (no torch: the command line's parser reads them)."""
from __future__ import annotations

from dataclasses import dataclass

from .algorithm import batch_memory_need
from .config import TrainConfig, with_default
from .fields import ConfigError, learning_rate, non_negative, option, positive
from .schedules import ANNEAL_HELP
from .value_norm import VALUE_NORM_HELP, VALUE_NORMS, check_value_norm


@dataclass
class ACConfig(TrainConfig):
    algo: str = with_default("algo", "ac")
    steps: int = option(2_000_000, "budget of environment steps", positive)
    envs_per_actor: int = with_default("envs_per_actor", 32)
    chunk_steps: int = with_default("chunk_steps", 8)
    batch_steps: int = option(256, "env steps per update (rounded up to whole chunks, and to an equal share "
                                         "from every actor)", positive)
    n_step: int = option(1, "steps in the critic's TD target (1 = TD(0))", positive, most=1000)
    actor_lr: float = option(1e-3, "policy network learning rate (Adam)", learning_rate)
    critic_lr: float = option(3e-3, "value network learning rate (Adam)", learning_rate)
    value_norm: str = option("none", VALUE_NORM_HELP, choices=VALUE_NORMS)
    anneal_lr: bool = option(False, ANNEAL_HELP)
    ent_coef: float = option(0.01, "entropy bonus weight (with --target-entropy, its starting value)", non_negative)
    target_entropy: float = option(0.0, "nats of policy entropy the bonus's weight adapts to keep (raised while "
                                        "the entropy is below, lowered above, at --actor-lr); 0: a fixed weight",
                                   non_negative)
    norm_adv: bool = option(False, "standardise the batch's TD errors before the policy step")
    max_grad_norm: float = option(1.0, "gradient-norm clip of each network", positive)
    max_policy_lag: int = option(2, "chunks acted by weights older than this many versions are dropped",
                                 non_negative)

    def check(self) -> None:
        check_value_norm(self.value_norm, self.gamma)
        if self.target_entropy and not self.ent_coef:
            raise ConfigError("--target-entropy adapts --ent-coef from its value, which must then be > 0")

    def memory_needs(self, env, actors_here: bool = True) -> list[tuple[str, int]]:
        """Every run's, and the samples of an update's batch."""
        return [*super().memory_needs(env, actors_here), batch_memory_need(self, env)]
