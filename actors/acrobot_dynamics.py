"""Acrobot's "book" dynamics for a batch of environments: Gymnasium's ``AcrobotEnv`` equations, RK4 over
dt = 0.2 in float64, angle wrapping and velocity bounds, on a (4, N) state array, with every constant
product and association as Gymnasium computes it, so each step agrees with ``AcrobotEnv`` bit for bit
(tests/actors/test_acrobot_slow.py). ``AcrobotVectorEnv`` (actors/acrobot.py) steps with it.
"""
from __future__ import annotations

import numpy as np
from gymnasium.envs.classic_control.acrobot import AcrobotEnv

PI = np.pi
_PHYS = AcrobotEnv  # the constants live on the class; reading them keeps one source of truth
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


def acrobot_terminal(state: np.ndarray, cos_angles: np.ndarray | None = None) -> np.ndarray:
    """The free end is above the target height: -cos(t1) - cos(t1 + t2) > 1, for a (4, N) state."""
    cos_theta1 = np.cos(state[0]) if cos_angles is None else cos_angles[0]
    height = np.cos(state[1] + state[0])
    height += cos_theta1  # -a - b == -(b + a) exactly: one negation fewer
    return height < MINUS_ONE
