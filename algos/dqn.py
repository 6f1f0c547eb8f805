"""DQN with experience replay, epsilon-greedy exploration, a target network and Double-DQN targets
(Mnih et al., 2015; van Hasselt et al., 2016), with n-step returns (Sutton, 1988; Hessel et al., 2018).

With --n-step 1 --no-double-dqn --no-anneal-lr --no-normalize-obs it is the textbook DQN of the 2015 paper."""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from zenrl.protocol import TrajectoryChunk, spans

from .adam import Adam
from .algorithm import Action, EnvInfo
from .base import Interruptible, SavesParts, StepMeans, clip_and_step
from .dqn_config import DQNConfig
from .networks import ObservationNormalizer, mlp
from .nstep import NStepStreams
from .replay import ReplayBuffer, Transitions
from .returns import double_dqn_targets


class QPolicy(nn.Module):
    """DQN's acting half: Q(s, .) and the epsilon-greedy behaviour that follows the global env-step schedule
    (``DQNConfig.epsilon``)."""

    def __init__(self, cfg: DQNConfig, obs_dim: int, num_actions: int, outputs_per_action: int = 1):
        super().__init__()
        self.cfg = cfg
        self.num_actions = num_actions
        self.normalizer = ObservationNormalizer(obs_dim, cfg.normalize_obs)
        self.q_net = mlp(obs_dim, cfg.hidden_sizes, num_actions * outputs_per_action, activation=nn.ReLU)

    def forward(self, obs: Tensor) -> Tensor:
        return self.q_net(self.normalizer(obs))

    @torch.no_grad()
    def act(self, obs: Tensor, env_steps: int | None = None, greedy: bool = False,
            generator: torch.Generator | None = None) -> Action:
        if env_steps is None and not greedy:  # epsilon would silently be --eps-start
            raise TypeError("QPolicy.act needs env_steps, where its epsilon schedule stands, unless greedy=True")
        greedy_actions = self(obs).argmax(dim=1)
        eps = 0.0 if greedy else self.cfg.epsilon(env_steps)
        explore = torch.rand(len(obs), generator=generator) < eps
        random_actions = torch.randint(0, self.num_actions, (len(obs),), generator=generator)
        actions = torch.where(explore, random_actions, greedy_actions)
        prob = eps / self.num_actions + (1.0 - eps) * (actions == greedy_actions).float()
        return Action(actions, prob.log())

    @torch.no_grad()
    def describe(self, obs: Tensor) -> dict[str, Tensor]:
        """What the figures draw: Q of each action, the state value max_a Q, the greedy action."""
        q = self(obs)
        return {"q": q, "value": q.max(dim=1).values, "greedy": q.argmax(dim=1)}


def dqn_loss(q: QPolicy, target: QPolicy, batch: Transitions, cfg: DQNConfig) -> dict[str, Tensor]:
    q_taken = q(batch.obs).gather(1, batch.actions.unsqueeze(1)).squeeze(1)
    with torch.no_grad():  # outside the graph: backward then runs over the batch's s only
        next_target = target(batch.next_obs)
        next_online = q(batch.next_obs) if cfg.double_dqn else next_target
        targets = double_dqn_targets(batch.returns, batch.terminated, next_online, next_target, batch.discount)
    return {"loss_q": F.smooth_l1_loss(q_taken, targets), "q_mean": q_taken.detach().mean()}


class DQNUpdater(SavesParts, Interruptible):
    """Replay, target network, epsilon schedule and updates owed per env step, around a loss of its
    own: a subclass with another network and loss (QR-DQN) changes only the four names below."""

    metric_names = ("loss_q", "q_mean", "epsilon", "lr", "gradient_steps", "replay_size")
    loss_terms = ("loss_q", "q_mean")  # what ``loss`` returns, averaged over an update; the first is stepped on
    network = QPolicy  # (cfg, obs_dim, num_actions) -> the online and the target network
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
        # in float64, which the normalizer folds in: one copy of the chunk's read-only observations, not a
        # float32 copy and then its float64 one
        self.policy.normalizer.update(torch.tensor(chunk.observations[:-1], dtype=torch.float64))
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
        means = StepMeans()
        done = 0
        for _ in range(n):
            if done and self.interrupted():  # a stop: the rest stay owed, for a resume
                break
            done += 1
            lr = cfg.learning_rate(self.gradient_steps)
            for group in self.optimizer.param_groups:
                group["lr"] = lr
            batch = self.replay.sample(cfg.batch_size)
            with spans.span("gradient step"):
                losses = self.loss(self.policy, self.target, batch, cfg)
                norm = clip_and_step(self.optimizer, losses[self.loss_terms[0]], self.policy.parameters(),
                                     cfg.max_grad_norm)
            # A skipped step still counts as one: the schedule of targets and broadcasts goes on.
            if norm is None:
                self.skipped_updates += 1
            else:
                means.add({k: losses[k] for k in self.loss_terms})
            self.gradient_steps += 1
            if self.gradient_steps % cfg.target_update_every == 0:
                self.target.load_state_dict(self.policy.state_dict())
        self.owed_updates -= done
        self.weights_due = self.gradient_steps % cfg.broadcast_every == 0
        return {**means.means(), "epsilon": cfg.epsilon(self.env_steps), "lr": lr,
                "gradient_steps": float(self.gradient_steps), "replay_size": float(self.replay.size)}

    def parts(self) -> dict:
        return {"policy": self.policy, "target": self.target, "optimizer": self.optimizer}

    def state_dict(self) -> dict:
        """Networks, optimiser and counters; the replay buffer is not saved (it refills)."""
        return {**super().state_dict(), "replay_rng": self.replay.rng.bit_generator.state}

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        self.replay.rng.bit_generator.state = state["replay_rng"]
