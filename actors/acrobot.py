"""Acrobot-v1 for many environments at once, integrated as one NumPy batch.

Gymnasium's ``AcrobotEnv`` steps one environment at a time in Python. This
class runs the same "book" dynamics, RK4 over dt = 0.2 in float64, the same
angle wrapping, velocity bounds, reward, termination and time limit (500 steps),
on a ``(num_envs, 4)`` state array. Every sub-environment keeps its own random
generator seeded as ``SyncVectorEnv`` seeds its copies, so resets agree with
Gymnasium's state for state (tests/test_acrobot.py checks all of this).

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

PI = np.pi
_PHYS = AcrobotEnv  # the constants live on the class; reading them keeps one source of truth
_SPEC = gym.spec("Acrobot-v1")  # and the solve threshold and time limit on Gymnasium's registration
TORQUES = np.asarray(_PHYS.AVAIL_TORQUE, dtype=np.float64)
_VELOCITY_BOUNDS = np.array([[_PHYS.MAX_VEL_1], [_PHYS.MAX_VEL_2]])


_m1, _m2 = _PHYS.LINK_MASS_1, _PHYS.LINK_MASS_2
_l1, _lc1, _lc2 = _PHYS.LINK_LENGTH_1, _PHYS.LINK_COM_POS_1, _PHYS.LINK_COM_POS_2
_i1 = _i2 = _PHYS.LINK_MOI
_G = 9.8


def _k(value: float) -> np.ndarray:
    """A constant as a 0-d float64 array: the same IEEE value as the Python float, but NumPy skips
    converting a Python scalar on every call (0.25 us instead of 0.40 us per operation here)."""
    return np.array(value, dtype=np.float64)


# AcrobotEnv._dsdt's constant products, associated as Gymnasium's expressions associate them.
D1_COS = _k(2 * _l1 * _lc2)
D1_LENGTHS = _k(_l1**2 + _lc2**2)
D1_LINK1 = _k(_m1 * _lc1**2)
LC2_SQUARED = _k(_lc2**2)
I1, I2, M2 = _k(_i1), _k(_i2), _k(_m2)
D2_CONST = _k(_m2 * _lc2**2 + _i2)
COUPLING = _k(_m2 * _l1 * _lc2)
MINUS_COUPLING = _k(-_m2 * _l1 * _lc2)
TWICE_COUPLING = _k(2 * _m2 * _l1 * _lc2)
PHI1_GRAVITY = _k((_m1 * _lc1 + _m2 * _l1) * _G)
PHI2_GRAVITY = _k(_m2 * _lc2 * _G)
HALF_PI = _k(PI / 2.0)
MINUS_ONE, TWO = _k(-1.0), _k(2.0)


def acrobot_derivatives(state: np.ndarray, torque: np.ndarray, out: np.ndarray) -> np.ndarray:
    """d/dt of a (4, N) state (rows theta1, theta2, dtheta1, dtheta2) into ``out``: AcrobotEnv._dsdt,
    "book" branch, with its operations in the same order so results agree to rounding: the acrobot is
    stiff near some states, where a different summation order grows to 1e-11 in one step. Even
    writing sin(x) for cos(x - pi/2), two calls fewer, costs a factor of ten in agreement (5e-13),
    and rollouts then part from Gymnasium's three times sooner. At a few hundred envs each NumPy
    call costs more than its arithmetic, so there are as few as the order allows, mostly in-place,
    with constants as 0-d arrays, and none that multiplies by an exact 1.0 (Acrobot-v1's masses and
    lengths make several products 1.0; x * 1.0 == x, so skipping them changes no bit).
    """
    theta1, theta2, dtheta1, dtheta2 = state
    cos2, sin2 = np.cos(theta2), np.sin(theta2)
    d1 = D1_COS * cos2  # m1 lc1^2 + m2 (l1^2 + lc2^2 + 2 l1 lc2 cos2) + i1 + i2
    d1 += D1_LENGTHS
    if _m2 != 1.0:
        d1 *= M2
    d1 += D1_LINK1
    d1 += I1
    d1 += I2
    d2 = COUPLING * cos2  # m2 (lc2^2 + l1 lc2 cos2) + i2
    d2 += LC2_SQUARED
    if _m2 != 1.0:
        d2 *= M2
    d2 += I2
    phi2 = theta1 + theta2  # m2 lc2 g cos(t1 + t2 - pi/2)
    phi2 -= HALF_PI
    np.cos(phi2, out=phi2)
    phi2 *= PHI2_GRAVITY
    # phi1 = -COUPLING dtheta2^2 sin2 - 2 COUPLING dtheta2 dtheta1 sin2 + PHI1 cos(t1 - pi/2) + phi2
    phi1 = dtheta2 * dtheta2
    phi1 *= MINUS_COUPLING
    phi1 *= sin2
    term = dtheta2 * dtheta1 if TWICE_COUPLING == 1.0 else (dtheta2 * TWICE_COUPLING) * dtheta1
    term *= sin2
    phi1 -= term
    gravity1 = theta1 - HALF_PI
    np.cos(gravity1, out=gravity1)
    gravity1 *= PHI1_GRAVITY
    phi1 += gravity1
    phi1 += phi2
    numerator = d2 / d1  # torque + d2 / d1 phi1 - COUPLING dtheta1^2 sin2 - phi2
    numerator *= phi1
    numerator += torque
    centripetal = dtheta1 * dtheta1
    centripetal *= COUPLING
    centripetal *= sin2
    numerator -= centripetal
    numerator -= phi2
    denominator = d2 * d2  # D2_CONST - d2^2 / d1
    denominator /= d1
    np.subtract(D2_CONST, denominator, out=denominator)
    ddtheta2 = np.divide(numerator, denominator, out=out[3])
    ddtheta1 = d2 * ddtheta2  # -(d2 ddtheta2 + phi1) / d1
    ddtheta1 += phi1
    ddtheta1 /= d1
    np.negative(ddtheta1, out=out[2])
    out[:2] = state[2:]  # d(theta)/dt = dtheta
    return out


def _wrap(x: np.ndarray, low: float, high: float) -> np.ndarray:
    """Gymnasium's ``wrap``: repeated shifts by the range, not a modulo, so results match to the bit."""
    span = high - low
    while (above := x > high).any():
        x = np.where(above, x - span, x)
    while (below := x < low).any():
        x = np.where(below, x + span, x)
    return x


def _axpy(a, x: np.ndarray, y: np.ndarray, out: np.ndarray) -> np.ndarray:
    """out = y + a * x, without temporaries."""
    np.multiply(x, a, out=out)
    out += y
    return out


def acrobot_step(state: np.ndarray, actions: np.ndarray, dt: float = _PHYS.dt) -> np.ndarray:
    """One RK4 step of dt for every column of a (4, N) ``state``, then wrap the angles and bound the
    velocities. Rows, not columns, hold the variables: each operation runs on all envs, contiguously."""
    torque = TORQUES[actions]
    dt, half, sixth = _k(dt), _k(dt / 2.0), _k(dt / 6.0)
    k1, k2, k3, k4, probe = np.empty((5, *state.shape))
    acrobot_derivatives(state, torque, k1)
    acrobot_derivatives(_axpy(half, k1, state, probe), torque, k2)
    acrobot_derivatives(_axpy(half, k2, state, probe), torque, k3)
    acrobot_derivatives(_axpy(dt, k3, state, probe), torque, k4)
    k2 *= TWO  # k1 + 2 k2 + 2 k3 + k4, in rk4's order
    k2 += k1
    k3 *= TWO
    k2 += k3
    k2 += k4
    new = _axpy(sixth, k2, state, k1)
    angles = new[:2]
    if np.abs(angles).max() > PI:  # rarely: one check of both angles, then Gymnasium's wrap
        new[0] = _wrap(new[0], -PI, PI)
        new[1] = _wrap(new[1], -PI, PI)
    np.minimum(new[2:], _VELOCITY_BOUNDS, out=new[2:])  # np.clip, without its Python overhead
    np.maximum(new[2:], -_VELOCITY_BOUNDS, out=new[2:])
    return new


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


def acrobot_terminal(state: np.ndarray, cos_angles: np.ndarray | None = None) -> np.ndarray:
    """The free end is above the target height: -cos(t1) - cos(t1 + t2) > 1, for a (4, N) state."""
    cos_theta1 = np.cos(state[0]) if cos_angles is None else cos_angles[0]
    height = np.cos(state[1] + state[0])
    height += cos_theta1  # -a - b == -(b + a) exactly: one negation fewer
    return height < MINUS_ONE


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
