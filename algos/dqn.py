"""DQN with experience replay, epsilon-greedy exploration, a target network and Double-DQN targets
(Mnih et al., 2015; van Hasselt et al., 2016), with n-step returns (Sutton, 1988; Hessel et al., 2018).

With --n-step 1 --no-double-dqn --no-anneal-lr --no-normalize-obs it is the textbook DQN of the 2015 paper."""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from zenrl.protocol import TrajectoryChunk

from .base import Adam, Algorithm, EnvInfo, Interruptible, SavesParts, annealed, clip_and_step
from .config import ConfigError, TrainConfig, learning_rate, non_negative, option, positive, probability
from .lazy import lazy_import
from .nstep import NStepStreams
from .replay import ReplayBuffer, Transitions
from .returns import double_dqn_targets

if TYPE_CHECKING:
    from torch import Tensor

    from .networks import QPolicy

torch = lazy_import("torch")
F = lazy_import("torch.nn.functional")
networks = lazy_import("zenrl.algos.networks")


@dataclass
class DQNConfig(TrainConfig):
    algo: str = option("dqn", "algorithm to train")
    steps: int = option(100_000, "budget of environment steps", positive)
    envs_per_actor: int = option(4, "environments each actor steps in one batch", positive)
    chunk_steps: int = option(8, "steps per environment in one trajectory chunk", positive)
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


def q_policy(cfg: DQNConfig, obs_dim: int, num_actions: int) -> QPolicy:
    """The acting half: Q(s, .) with epsilon-greedy behaviour on ``cfg.epsilon``'s schedule
    (``networks.QPolicy``, loaded with torch when one is built)."""
    return networks.QPolicy(cfg, obs_dim, num_actions)


def dqn_loss(q: QPolicy, target: QPolicy, batch: Transitions, cfg: DQNConfig) -> dict[str, Tensor]:
    q_taken = q(batch.obs).gather(1, batch.actions.unsqueeze(1)).squeeze(1)
    with torch.no_grad():  # outside the graph: backward then runs over the batch's s only
        next_target = target(batch.next_obs)
        next_online = q(batch.next_obs) if cfg.double_dqn else next_target
        targets = double_dqn_targets(batch.returns, batch.terminated, next_online, next_target, batch.discount)
    return {"loss_q": F.smooth_l1_loss(q_taken, targets), "q_mean": q_taken.detach().mean()}


class DQNLearner(SavesParts, Interruptible):
    """Replay, target network, epsilon schedule and updates owed per env step, around a loss of its
    own: a subclass with another network and loss (QR-DQN) changes only the four names below."""

    metric_names = ("loss_q", "q_mean", "epsilon", "lr", "gradient_steps", "replay_size")
    loss_terms = ("loss_q", "q_mean")  # what ``loss`` returns, averaged over an update; the first is stepped on
    network = staticmethod(q_policy)  # (cfg, obs_dim, num_actions) -> the online and the target network
    loss = staticmethod(dqn_loss)  # (online, target, batch, cfg) -> {name in loss_terms: tensor}
    counters = ("gradient_steps", "env_steps", "owed_updates")

    def __init__(self, cfg: DQNConfig, env: EnvInfo):
        self.cfg = cfg
        self.policy = self.network(cfg, env.obs_dim, env.num_actions)
        self.critic = None  # max_a Q is its value
        self.target = self.network(cfg, env.obs_dim, env.num_actions)
        self.target.load_state_dict(self.policy.state_dict())
        self.target.requires_grad_(False)
        self.optimizer = Adam(self.policy.parameters(), lr=cfg.lr)
        self.replay = ReplayBuffer(cfg.replay_size, env.obs_dim, cfg.gamma, cfg.n_step, seed=cfg.seed)
        self.streams = NStepStreams(cfg.gamma, cfg.n_step)  # not saved: a resumed learner starts its streams afresh
        self.owed_updates = 0.0  # replay_ratio * env steps seen, minus updates done
        self.gradient_steps = 0
        self.env_steps = 0
        self.weights_due = False
        self.skipped_updates = 0  # gradient steps whose loss or gradient was not finite

    def observe(self, chunk: TrajectoryChunk, version: int) -> int:
        self.replay.add(*self.streams.add(chunk))
        self.policy.normalizer.update(torch.tensor(chunk.observations[:-1]))
        self.env_steps += chunk.num_steps
        if self.replay.size >= self.cfg.learning_starts:
            self.owed_updates += self.cfg.replay_ratio * chunk.num_steps
        return 0

    def ready(self, stalled: bool = False) -> bool:
        return self.owed_updates >= 1.0

    @property
    def holding(self) -> int:
        return int(self.ready())

    def update(self) -> dict[str, float]:
        """Pays the updates the newest data is owed, up to the next broadcast."""
        cfg = self.cfg
        n = min(int(self.owed_updates), cfg.broadcast_every - self.gradient_steps % cfg.broadcast_every)
        totals = dict.fromkeys(self.loss_terms, 0.0)
        taken = done = 0
        for _ in range(n):
            if done and self.interrupted():  # a stop: the rest stay owed, for a resume
                break
            done += 1
            lr = cfg.learning_rate(self.gradient_steps)
            for group in self.optimizer.param_groups:
                group["lr"] = lr
            losses = self.loss(self.policy, self.target, self.replay.sample(cfg.batch_size), cfg)
            # A skipped step still counts as one: the schedule of targets and broadcasts goes on.
            if clip_and_step(self.optimizer, losses[self.loss_terms[0]], self.policy.parameters(),
                             cfg.max_grad_norm) is None:
                self.skipped_updates += 1
            else:
                taken += 1
                for k in totals:
                    totals[k] += losses[k].item()
            self.gradient_steps += 1
            if self.gradient_steps % cfg.target_update_every == 0:
                self.target.load_state_dict(self.policy.state_dict())
        self.owed_updates -= done
        self.weights_due = self.gradient_steps % cfg.broadcast_every == 0
        means = {k: v / taken for k, v in totals.items()} if taken else {}
        return {**means, "epsilon": cfg.epsilon(self.env_steps), "lr": lr,
                "gradient_steps": float(self.gradient_steps), "replay_size": float(self.replay.size)}

    def parts(self) -> dict:
        return {"policy": self.policy, "target": self.target, "optimizer": self.optimizer}

    def state_dict(self) -> dict:
        """Networks, optimiser and counters; the replay buffer is not saved (it refills)."""
        return {**super().state_dict(), "replay_rng": self.replay.rng.bit_generator.state}

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        self.replay.rng.bit_generator.state = state["replay_rng"]


ALGORITHM = Algorithm(
    name="dqn",
    config=DQNConfig,
    make_policy=q_policy,
    make_learner=DQNLearner,
    chunks_per_update=lambda cfg: 1,
    summary="DQN: replay, epsilon-greedy, target network, Double-DQN and 3-step targets, Huber loss",
    headline_metrics=(("epsilon", "eps"),),
    count_metrics=("gradient_steps", "replay_size"),
)
