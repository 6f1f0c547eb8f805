"""Acrobot-v1 for many environments at once, integrated as one NumPy batch.

Gymnasium's ``AcrobotEnv`` steps one environment at a time in Python. This
class runs the same "book" dynamics, RK4 over dt = 0.2 in float64, the same
angle wrapping, velocity bounds, reward, termination and time limit (500 steps),
on a ``(num_envs, 4)`` state array. Every sub-environment keeps its own random
generator seeded as ``SyncVectorEnv`` seeds its copies, so resets agree with
Gymnasium's state for state (tests/actors/test_acrobot.py and test_acrobot_slow.py check all of this).

    env = AcrobotVectorEnv(256)
    # or: gymnasium.make_vec("zenrl/Acrobot-v1", 256, vectorization_mode="vector_entry_point")
    obs, info = env.reset(seed=0)          # sub-env i is seeded with 0 + i
    obs, reward, terminated, truncated, info = env.step(actions)
"""
from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.envs.classic_control import utils
from gymnasium.envs.classic_control.acrobot import AcrobotEnv
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .acrobot_dynamics import acrobot_step, acrobot_terminal

_PHYS = AcrobotEnv  # the constants live on the class; reading them keeps one source of truth
_SPEC = gym.spec("Acrobot-v1")  # and the solve threshold and time limit on Gymnasium's registration

def acrobot_observation(state: np.ndarray, cos_angles: np.ndarray | None = None) -> np.ndarray:
    """(N, 6) float32 [cos t1, sin t1, cos t2, sin t2, dt1, dt2] of a (4, N) state, as AcrobotEnv._get_ob.
    ``cos_angles``: np.cos(state[:2]), when the caller has it already."""
    cos_angles = np.cos(state[:2]) if cos_angles is None else cos_angles
    rows = np.empty((6, state.shape[1]), dtype=np.float32)  # filled row-wise (contiguous), copied once
    rows[0:4:2] = cos_angles
    rows[1:4:2] = np.sin(state[:2])
    rows[4:] = state[2:]
    return np.ascontiguousarray(rows.T)


def acrobot_angles(observations: np.ndarray) -> np.ndarray:
    """(n, 4) theta1, theta2, dtheta1, dtheta2 of (n, 6) observations: ``acrobot_observation`` undone."""
    return np.stack([np.arctan2(observations[:, 1], observations[:, 0]),
                     np.arctan2(observations[:, 3], observations[:, 2]), observations[:, 4], observations[:, 5]], 1)


class AcrobotVectorEnv(VectorEnv):
    """Acrobot-v1 x ``num_envs`` as one NumPy batch; a drop-in for
    ``gymnasium.make_vec("Acrobot-v1", num_envs, vectorization_mode="sync")``."""

    metadata = {"render_modes": [], "render_fps": 15, "autoreset_mode": AutoresetMode.NEXT_STEP}
    reward_range = (-1.0, 0.0)  # -1 per step, 0 on reaching the goal (``_advance``)

    def __init__(self, num_envs: int, max_episode_steps: int = _SPEC.max_episode_steps,
                 autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP, render_mode: str | None = None):
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        if render_mode is not None:
            raise ValueError("AcrobotVectorEnv does not render; use zenrl render for animations")
        self.num_envs = int(num_envs)
        self.max_episode_steps = int(max_episode_steps)
        self.autoreset_mode = AutoresetMode(autoreset_mode)
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode}
        self.render_mode = None
        high = np.array([1.0, 1.0, 1.0, 1.0, _PHYS.MAX_VEL_1, _PHYS.MAX_VEL_2], dtype=np.float32)
        self.single_observation_space = spaces.Box(low=-high, high=high, dtype=np.float32)
        self.single_action_space = spaces.Discrete(3)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.spec = None
        self._rngs: list[np.random.Generator] = [seeding.np_random(None)[0] for _ in range(self.num_envs)]
        self._state = np.zeros((4, self.num_envs), dtype=np.float64)  # rows: theta1, theta2, dtheta1, dtheta2
        self._elapsed = np.zeros(self.num_envs, dtype=np.int64)
        self._needs_reset = np.zeros(self.num_envs, dtype=bool)
        self._reset_bounds = (-0.1, 0.1)

    # --- the physical state, for tests and diagnostics -----------------------
    @property
    def state(self) -> np.ndarray:
        """(num_envs, 4) in AcrobotEnv.state's layout; a view, so ``env.state[i] = s`` writes through."""
        return self._state.T

    @state.setter
    def state(self, value: np.ndarray) -> None:
        value = np.asarray(value, dtype=np.float64)
        if value.shape != (self.num_envs, 4):
            raise ValueError(f"state must have shape {(self.num_envs, 4)}, got {value.shape}")
        self._state = np.ascontiguousarray(value.T)

    @property
    def elapsed_steps(self) -> np.ndarray:
        return self._elapsed

    # --- Gymnasium API ------------------------------------------------------
    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        mask = np.ones(self.num_envs, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        if mask.shape != (self.num_envs,) or not mask.any():
            raise ValueError(f"options['reset_mask'] must be a bool array of shape ({self.num_envs},) "
                             "with at least one True")
        if seed is None:
            seeds: list[int | None] = [None] * self.num_envs
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"{len(seeds)} seeds for {self.num_envs} environments")
        self._reset_bounds = utils.maybe_parse_reset_bounds(options, -0.1, 0.1)
        for i in np.flatnonzero(mask):
            if seeds[i] is not None:
                self._rngs[i] = seeding.np_random(seeds[i])[0]
        self._reset_envs(mask, seeded=True)
        return acrobot_observation(self._state), {}

    def _reset_envs(self, mask: np.ndarray, seeded: bool = False) -> None:
        # Gymnasium draws a float32 state from each env's own generator; resets
        # are rare next to steps, so a loop over the resetting envs is cheap.
        low, high = self._reset_bounds
        for i in np.flatnonzero(mask):
            self._state[:, i] = self._rngs[i].uniform(low=low, high=high, size=(4,)).astype(np.float32)
        self._elapsed[mask] = 0
        self._needs_reset[mask] = False

    def step(self, actions) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        actions = np.asarray(actions)
        if actions.shape != (self.num_envs,):
            raise ValueError(f"actions must have shape ({self.num_envs},), got {actions.shape}")
        if actions.size and (actions.min() < 0 or actions.max() > 2):
            raise ValueError("Acrobot actions are 0, 1 or 2")
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            return self._step_next_step_autoreset(actions)
        if self.autoreset_mode == AutoresetMode.SAME_STEP:
            return self._step_same_step_autoreset(actions)
        if self._needs_reset.any():
            raise RuntimeError("autoreset is disabled and some environments ended: reset them with reset_mask")
        return self._advance(actions) + ({},)

    def _advance(self, actions: np.ndarray, active: np.ndarray | None = None):
        """Step the ``active`` envs (None: all of them, the common case, with fewer NumPy calls);
        the others keep their state and report reward 0."""
        new_state = acrobot_step(self._state, actions)
        self._state = new_state if active is None else np.where(active, new_state, self._state)
        self._elapsed += 1 if active is None else active
        cos_angles = np.cos(self._state[:2])
        terminated = acrobot_terminal(self._state, cos_angles)
        truncated = self._elapsed >= self.max_episode_steps
        if active is not None:
            terminated &= active
            truncated &= active
        reward = terminated - 1.0  # -1 per step, 0 on reaching the goal
        if active is not None:
            reward *= active
        self._needs_reset = terminated | truncated
        return acrobot_observation(self._state, cos_angles), reward, terminated, truncated

    def _step_next_step_autoreset(self, actions):
        resetting = self._needs_reset.copy()
        any_resetting = resetting.any()
        obs, reward, terminated, truncated = self._advance(actions, ~resetting if any_resetting else None)
        if any_resetting:
            self._reset_envs(resetting)
            obs[resetting] = acrobot_observation(self._state[:, resetting])
        return obs, reward, terminated, truncated, {}

    def _step_same_step_autoreset(self, actions):
        obs, reward, terminated, truncated = self._advance(actions)
        done = terminated | truncated
        info: dict[str, Any] = {}
        if done.any():
            final_obs = np.full(self.num_envs, None, dtype=object)
            for i in np.flatnonzero(done):
                final_obs[i] = obs[i].copy()
            info = {"final_obs": final_obs, "_final_obs": done.copy(), "final_info": {}, "_final_info": done.copy()}
            self._reset_envs(done)
            obs[done] = acrobot_observation(self._state[:, done])
        return obs, reward, terminated, truncated, info


ENV_ID = "zenrl/Acrobot-v1"


def register() -> None:
    """Make ``gymnasium.make_vec("zenrl/Acrobot-v1", n, vectorization_mode="vector_entry_point")`` work."""
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="gymnasium.envs.classic_control.acrobot:AcrobotEnv",
                     vector_entry_point="zenrl.actors.acrobot:AcrobotVectorEnv",
                     reward_threshold=_SPEC.reward_threshold, max_episode_steps=_SPEC.max_episode_steps)


register()
