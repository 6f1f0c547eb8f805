"""AcrobotVectorEnv is Gymnasium's Acrobot-v1, batched: the same dynamics, resets, rewards and limits."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from tests.actors.test_acrobot import gymnasium_states
from zenrl.actors.acrobot import AcrobotVectorEnv

MAX_VEL_1, MAX_VEL_2 = 4 * np.pi, 9 * np.pi


def random_states(rng: np.random.Generator, n: int) -> np.ndarray:
    """The whole state space and a bit beyond: a third of the angles within 1e-3 of the +-pi wrap point,
    velocities up to 1.25x their bounds (the env clips them after the step).

    Why not further out: the reference squares with libm pow, which differs from x*x by one ulp
    on about 0.1% of inputs, and RK4 scales that ulp with the squared velocity. At 1.25x the bound the
    worst state error is still far under 1e-12; at 1.5x one state in 100,000 reaches 1.9e-12."""
    angles = rng.uniform(-np.pi, np.pi, size=(n, 2))
    near_wrap = rng.random((n, 2)) < 0.33
    angles[near_wrap] = np.sign(rng.uniform(-1, 1, near_wrap.sum())) * (np.pi - rng.uniform(0, 1e-3, near_wrap.sum()))
    velocities = rng.uniform(-1.25, 1.25, size=(n, 2)) * [MAX_VEL_1, MAX_VEL_2]
    at_bound = rng.random((n, 2)) < 0.1
    velocities[at_bound] = np.sign(velocities[at_bound]) * np.broadcast_to([MAX_VEL_1, MAX_VEL_2], (n, 2))[at_bound]
    return np.column_stack([angles, velocities])


@pytest.mark.slow
def test_one_step_matches_gymnasium_on_20k_random_states():
    rng = np.random.default_rng(1234)
    n = 20_000
    states = random_states(rng, n)
    actions = rng.integers(0, 3, size=n)
    env = AcrobotVectorEnv(n, autoreset_mode="Disabled")
    env.reset(seed=0)
    env.state = states
    obs, reward, terminated, truncated, _ = env.step(actions)

    reference = gym.make("Acrobot-v1").unwrapped
    reference.reset(seed=0)
    ref_state = np.empty((n, 4))
    ref_obs = np.empty((n, 6), dtype=np.float32)
    ref_reward = np.empty(n)
    ref_terminated = np.empty(n, dtype=bool)
    for i in range(n):
        reference.state = states[i].copy()
        ref_obs[i], ref_reward[i], ref_terminated[i], _, _ = reference.step(int(actions[i]))
        ref_state[i] = reference.state
    assert np.abs(env.state - ref_state).max() <= 1e-12
    np.testing.assert_allclose(obs, ref_obs, atol=1e-6, rtol=0)
    np.testing.assert_array_equal(reward, ref_reward)
    np.testing.assert_array_equal(terminated, ref_terminated)
    assert not truncated.any()
    assert 0 < ref_terminated.sum() < n  # the sample covers both outcomes


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["NextStep", "SameStep"])
def test_rollout_matches_sync_vector_env_while_states_agree(mode):
    """2,000 steps of a fixed action sequence over 8 envs, through several resets.

    The dynamics are chaotic: rounding differences of 1e-16 (vectorised vs scalar
    cos/sin) grow by orders of magnitude per swing, so after enough steps the two
    trajectories legitimately part. The comparison therefore runs while the states
    agree to 1e-9, and the test requires that horizon to cover most of the run."""
    n = 8
    ours = AcrobotVectorEnv(n, autoreset_mode=mode)
    theirs = gym.make_vec("Acrobot-v1", num_envs=n, vectorization_mode="sync", vector_kwargs={"autoreset_mode": mode})
    obs_a, _ = ours.reset(seed=42)
    obs_b, _ = theirs.reset(seed=42)
    np.testing.assert_allclose(obs_a, obs_b, atol=1e-6)
    np.testing.assert_array_equal(ours.state, gymnasium_states(theirs))
    # actions that pump energy (bang-bang on the second joint's velocity) so episodes terminate and reset
    rng = np.random.default_rng(0)
    agreed, ends = 0, 0
    for t in range(2000):
        actions = np.where(obs_a[:, 5] > 0, 2, 0) if t % 3 else rng.integers(0, 3, n)
        obs_a, r_a, term_a, trunc_a, info_a = ours.step(actions)
        obs_b, r_b, term_b, trunc_b, info_b = theirs.step(actions)
        if np.abs(ours.state - gymnasium_states(theirs)).max() > 1e-9:
            break
        np.testing.assert_array_equal(r_a, r_b)
        np.testing.assert_array_equal(term_a, term_b)
        np.testing.assert_array_equal(trunc_a, trunc_b)
        np.testing.assert_allclose(obs_a, obs_b, atol=1e-5)
        if mode == "SameStep" and "final_obs" in info_b:
            np.testing.assert_array_equal(info_a["_final_obs"], info_b["_final_obs"])
            for i in np.flatnonzero(info_b["_final_obs"]):
                np.testing.assert_allclose(info_a["final_obs"][i], info_b["final_obs"][i], atol=1e-5)
        ends += int((term_b | trunc_b).sum())
        agreed = t + 1
    assert agreed >= 1000, f"states parted after {agreed} steps"
    assert ends >= 8, "the comparison must cover resets"
