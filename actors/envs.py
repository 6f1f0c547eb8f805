"""Vector environments for actors and evaluation, and the facts about an env id a run needs."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode

from zenrl.algos.base import EnvInfo

from .acrobot import AcrobotVectorEnv

# Seeds of evaluation episodes live far from every training seed, so evaluation never replays training starts.
EVAL_SEED_OFFSET = 1_000_000_007
SOLVE_WINDOW = 100  # an env is solved when the mean return of this many consecutive episodes reaches its threshold
# An unbounded observation dimension (CartPole's velocities) still holds nothing this large from a real
# env; a 1e30 would overflow the normalizer's float32 variance.
UNBOUNDED_OBS_LIMIT = 1e6


def env_info(env_id: str) -> EnvInfo:
    """The spaces, solve threshold, time limit and observation bounds (infinite ones replaced by
    UNBOUNDED_OBS_LIMIT) of ``env_id``; refuses what zenrl cannot train on."""
    try:
        spec = gym.spec(env_id)
    except gym.error.Error as exc:
        raise ValueError(f"--env-id {env_id!r}: {exc}") from None
    try:
        env = gym.make(env_id)
    except gym.error.DependencyNotInstalled as exc:  # LunarLander without Box2D: the message says what to install
        raise ValueError(f"--env-id {env_id!r}: {exc}") from None
    try:
        obs_space, act_space = env.observation_space, env.action_space
    finally:
        env.close()
    if not isinstance(act_space, gym.spaces.Discrete):
        raise ValueError(f"--env-id {env_id!r}: zenrl needs discrete actions, this env has {act_space}")
    if not isinstance(obs_space, gym.spaces.Box) or len(obs_space.shape) != 1:
        raise ValueError(f"--env-id {env_id!r}: zenrl needs flat Box observations, this env has {obs_space}")
    low = np.maximum(np.asarray(obs_space.low, np.float64), -UNBOUNDED_OBS_LIMIT)
    high = np.minimum(np.asarray(obs_space.high, np.float64), UNBOUNDED_OBS_LIMIT)
    return EnvInfo(int(obs_space.shape[0]), int(act_space.n), spec.reward_threshold, spec.max_episode_steps,
                   tuple(low.tolist()), tuple(high.tolist()))


def make_vector_env(env_id: str, num_envs: int, autoreset_mode=AutoresetMode.SAME_STEP) -> gym.vector.VectorEnv:
    """Acrobot-v1 runs on zenrl's batched NumPy implementation; any other id on Gymnasium's SyncVectorEnv.
    Actors use same-step autoreset: the final observation of an ended episode is in ``info["final_obs"]``."""
    if env_id == "Acrobot-v1":
        return AcrobotVectorEnv(num_envs, autoreset_mode=autoreset_mode)
    return gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="sync",
                        vector_kwargs={"autoreset_mode": autoreset_mode})


def final_observations(info: dict, done: np.ndarray, obs_dim: int) -> np.ndarray:
    """(k, D) final observations of the envs where ``done`` (same-step autoreset)."""
    if not done.any():
        return np.zeros((0, obs_dim), dtype=np.float32)
    return np.stack([np.asarray(o, dtype=np.float32) for o in info["final_obs"][done]])
