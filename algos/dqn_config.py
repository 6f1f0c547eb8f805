"""DQN's hyperparameters and their flags, and its epsilon and learning-rate schedules (no torch: the
command line's parser reads them)."""
from __future__ import annotations

from dataclasses import dataclass

from .config import TrainConfig, with_default
from .fields import ConfigError, learning_rate, non_negative, option, positive, probability
from .memory import sample_bytes, setting_need, transition_bytes
from .schedules import annealed


@dataclass
class DQNConfig(TrainConfig):
    algo: str = with_default("algo", "dqn")
    steps: int = option(100_000, "budget of environment steps", positive)
    envs_per_actor: int = with_default("envs_per_actor", 4)
    chunk_steps: int = with_default("chunk_steps", 8)
    hidden: str = option("128,128", "hidden layer sizes of the Q network, comma-separated")
    lr: float = option(1e-3, "Q network learning rate (Adam) at step 0", learning_rate)
    anneal_lr: bool = option(True, "the learning rate falls linearly from --lr to 0 over the budget's gradient steps: "
                                   "the Q values settle, so the trained greedy policy does not flip between "
                                   "updates")
    batch_size: int = option(128, "transitions per gradient step", positive)
    replay_size: int = option(50_000, "replay buffer capacity in transitions", positive)
    learning_starts: int = option(1_000, "transitions in replay before the first update", non_negative)
    replay_ratio: float = option(1.0, "gradient updates per environment step", positive)
    target_update_every: int = option(100, "gradient updates between target-network copies (not env steps: at "
                                           "--replay-ratio R, one copy every this / R env steps)", positive)
    broadcast_every: int = option(32, "gradient updates between weight broadcasts to the actors", positive)
    eps_start: float = option(1.0, "epsilon at step 0", probability)
    eps_end: float = option(0.02, "epsilon after the decay", probability)
    eps_decay_steps: int = option(10_000, "env steps over which epsilon falls linearly to --eps-end", positive)
    n_step: int = option(3, "steps in each replayed TD target; 1 is the textbook one-step target, 3 (as in "
                            "Rainbow) carries the goal's signal back three times faster", positive, most=1000)
    double_dqn: bool = option(True, "Double-DQN targets (online argmax, target value)")
    max_grad_norm: float = option(10.0, "global gradient-norm clip", positive)
    max_policy_lag: int = option(1_000_000, "off-policy: replay keeps data of any age", non_negative)

    def check(self) -> None:
        if self.batch_size > self.replay_size:
            raise ConfigError(f"--batch-size {self.batch_size} exceeds --replay-size {self.replay_size}")
        if self.learning_starts >= self.steps:
            raise ConfigError(f"--learning-starts {self.learning_starts} is not below --steps {self.steps}: no "
                              "gradient step would ever run")
        if self.eps_start < self.eps_end:
            raise ConfigError(f"--eps-start {self.eps_start} is below --eps-end {self.eps_end}: epsilon would rise "
                              "as training goes on, exploring most when the Q values are best")

    def memory_needs(self, env, actors_here: bool = True) -> list[tuple[str, int]]:
        """Every run's, the replay buffer's transitions and a gradient step's samples."""
        return [*super().memory_needs(env, actors_here),
                setting_need(self, "replay_size", self.replay_size, transition_bytes(env)),
                setting_need(self, "batch_size", self.batch_size, sample_bytes(self, env))]

    def epsilon(self, env_steps: int) -> float:
        fraction = min(1.0, env_steps / self.eps_decay_steps)
        return self.eps_start + fraction * (self.eps_end - self.eps_start)

    def gradient_step_budget(self) -> float:
        """The gradient steps the budget pays for: one per --replay-ratio env steps after --learning-starts."""
        return self.replay_ratio * (self.steps - self.learning_starts)

    def learning_rate(self, gradient_step: int) -> float:
        """Adam's rate for gradient step k (from 0) of K: lr * (1 - k / K), so the last step of the budget
        still learns (lr / K); steps past the budget's K, which a last chunk can owe, take 0."""
        if not self.anneal_lr:
            return self.lr
        return annealed(self.lr, gradient_step, self.gradient_step_budget())
