"""PPO's hyperparameters and their flags (no torch: the command line's parser reads them)."""
from __future__ import annotations

from dataclasses import dataclass

from .algorithm import batch_memory_need
from .config import TrainConfig, with_default
from .fields import ConfigError, learning_rate, non_negative, open_unit, option, positive, probability
from .memory import sample_bytes, setting_need
from .schedules import ANNEAL_HELP
from .value_norm import VALUE_NORM_HELP, VALUE_NORMS, check_value_norm


@dataclass
class PPOConfig(TrainConfig):
    algo: str = with_default("algo", "ppo")
    steps: int = option(1_000_000, "budget of environment steps", positive)
    envs_per_actor: int = with_default("envs_per_actor", 32)
    chunk_steps: int = with_default("chunk_steps", 32)
    batch_steps: int = option(2048, "env steps per PPO update (rounded up to whole chunks, and to an equal "
                                          "share from every actor)", positive)
    epochs: int = option(4, "passes over each batch", positive, most=1000)
    minibatch_size: int = option(512, "samples per gradient step", positive)
    clip_eps: float = option(0.2, "clip range epsilon of the surrogate ratio (the ratio is kept in [1 - eps, "
                                  "1 + eps])", open_unit)
    gae_lambda: float = option(0.95, "GAE lambda", probability)
    actor_lr: float = option(2e-3, "policy network learning rate (Adam)", learning_rate)
    critic_lr: float = option(2e-3, "value network learning rate (Adam)", learning_rate)
    anneal_lr: bool = option(False, ANNEAL_HELP)
    ent_coef: float = option(0.01, "entropy bonus weight", non_negative)
    vf_coef: float = option(0.5, "value loss weight", non_negative)
    value_norm: str = option("none", VALUE_NORM_HELP, choices=VALUE_NORMS)
    max_grad_norm: float = option(0.5, "gradient-norm clip: of both networks' gradients together, or of each "
                                       "network's with --clip-apart", positive)
    clip_apart: bool = option(False, "clip the policy's and the critic's gradients to --max-grad-norm each, not "
                                     "their global norm: together, the critic's error sets the policy's step")
    norm_adv: bool = option(True, "normalise advantages per minibatch")
    max_policy_lag: int = option(1, "chunks acted by weights older than this many versions are dropped",
                                 non_negative)

    def check(self) -> None:
        check_value_norm(self.value_norm, self.gamma)
        if self.minibatch_size > self.batch_steps:
            raise ConfigError(f"--minibatch-size {self.minibatch_size} exceeds --batch-steps {self.batch_steps}")

    def memory_needs(self, env, actors_here: bool = True) -> list[tuple[str, int]]:
        """Every run's, and the samples of an update's batch and of a minibatch's gradient step."""
        return [*super().memory_needs(env, actors_here),
                batch_memory_need(self, env),
                setting_need(self, "minibatch_size", self.minibatch_size, sample_bytes(self, env))]
