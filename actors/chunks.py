"""Building an actor's trajectory chunks: the buffers of one chunk, and the episodes that run across chunks."""
from __future__ import annotations

import numpy as np

from zenrl.protocol import TrajectoryChunk

from .envs import final_observations


class ChunkBuilder:
    """One chunk's steps, in buffers reused from chunk to chunk, and each env's running episode:

        builder.start(obs)
        for t in range(chunk_steps):
            obs, reward, terminated, truncated, info = env.step(actions)
            builder.record(t, actions, logp, obs, reward, terminated, truncated, info)
        chunk = builder.finish(seq, policy_version)   # its arrays are the buffers: encode it before the next start
    """

    def __init__(self, run_id: str, actor_id: int, chunk_steps: int, num_envs: int, obs_dim: int):
        t, n, d = chunk_steps, num_envs, obs_dim
        self.run_id, self.actor_id = run_id, actor_id
        self.running_return = np.zeros(n, dtype=np.float64)
        self.running_length = np.zeros(n, dtype=np.int64)
        self.observations = np.zeros((t + 1, n, d), dtype=np.float32)
        self.actions = np.zeros((t, n), dtype=np.int64)
        self.rewards = np.zeros((t, n), dtype=np.float32)
        self.terminated = np.zeros((t, n), dtype=bool)
        self.truncated = np.zeros((t, n), dtype=bool)
        self.logp = np.zeros((t, n), dtype=np.float32)
        self.episode_steps = self.running_length.copy()  # each env's episode's steps before the chunk
        self.finals: list[np.ndarray] = []  # final observations of the episodes that ended, per step
        self.ended_returns: list[float] = []  # the returns and lengths of the episodes that ended in the chunk
        self.ended_lengths: list[int] = []

    def restart_episodes(self) -> None:
        """Every env begins a new episode (the envs were reset)."""
        self.running_return[:] = 0.0
        self.running_length[:] = 0

    def start(self, obs: np.ndarray) -> None:
        self.episode_steps = self.running_length.copy()
        self.finals, self.ended_returns, self.ended_lengths = [], [], []
        self.observations[0] = obs

    def record(self, t: int, actions: np.ndarray, logp: np.ndarray, obs: np.ndarray, reward: np.ndarray,
               terminated: np.ndarray, truncated: np.ndarray, info: dict) -> None:
        """Step ``t``: the actions taken in the observations of row t, and what the envs returned."""
        self.actions[t] = actions
        self.logp[t] = logp
        self.rewards[t] = reward
        self.terminated[t] = terminated
        self.truncated[t] = truncated
        self.running_return += reward
        self.running_length += 1
        done = terminated | truncated
        if done.any():
            self.finals.append(final_observations(info, truncated, self.observations.shape[2]))
            self.ended_returns.extend(self.running_return[done].tolist())
            self.ended_lengths.extend(self.running_length[done].tolist())
            self.running_return[done] = 0.0
            self.running_length[done] = 0
        self.observations[t + 1] = obs

    def finish(self, seq: int, policy_version: int) -> TrajectoryChunk:
        obs_dim = self.observations.shape[2]
        return TrajectoryChunk(
            run_id=self.run_id, actor_id=self.actor_id, seq=seq, policy_version=policy_version,
            observations=self.observations, actions=self.actions, rewards=self.rewards,
            terminated=self.terminated, truncated=self.truncated,
            final_observations=np.concatenate(self.finals) if self.finals else np.zeros((0, obs_dim), np.float32),
            behaviour_logp=self.logp,
            episode_returns=np.asarray(self.ended_returns, dtype=np.float32),
            episode_lengths=np.asarray(self.ended_lengths, dtype=np.int64), episode_steps=self.episode_steps,
        )
