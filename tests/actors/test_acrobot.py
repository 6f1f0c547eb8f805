"""AcrobotVectorEnv is Gymnasium's Acrobot-v1, batched: the same dynamics, resets, rewards and limits."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from zenrl.actors.acrobot import ENV_ID, AcrobotVectorEnv


def gymnasium_states(venv) -> np.ndarray:
    return np.array([e.unwrapped.state for e in venv.envs], dtype=np.float64)


def test_truncation_at_500_steps_and_autoreset_continues_each_envs_stream():
    ours = AcrobotVectorEnv(3)
    theirs = gym.make_vec("Acrobot-v1", num_envs=3, vectorization_mode="sync")
    ours.reset(seed=7)
    theirs.reset(seed=7)
    for t in range(501):  # actions 1 (no torque) never swing up, so every episode hits the limit
        _, _, term_a, trunc_a, _ = ours.step(np.ones(3, dtype=np.int64))
        _, _, term_b, trunc_b, _ = theirs.step(np.ones(3, dtype=np.int64))
        np.testing.assert_array_equal(trunc_a, trunc_b)
        if t == 499:
            assert trunc_a.all() and not term_a.any()
    # step 501 was the next-step autoreset: both drew the next initial state from each env's own stream
    np.testing.assert_array_equal(ours.state, gymnasium_states(theirs))


def test_reset_seeds_sub_env_i_with_seed_plus_i():
    ours = AcrobotVectorEnv(4)
    ours.reset(seed=10)
    for i in range(4):
        single = gym.make("Acrobot-v1")
        single.reset(seed=10 + i)
        np.testing.assert_array_equal(ours.state[i], single.unwrapped.state)


def test_registered_for_make_vec_and_spaces_match():
    env = gym.make_vec(ENV_ID, num_envs=5, vectorization_mode="vector_entry_point")
    assert isinstance(env, AcrobotVectorEnv) and env.num_envs == 5
    reference = gym.make("Acrobot-v1")
    assert env.single_observation_space == reference.observation_space
    assert env.single_action_space == reference.action_space
    assert gym.spec(ENV_ID).reward_threshold == -100.0


def test_state_is_assignable_and_validated():
    env = AcrobotVectorEnv(2)
    env.reset(seed=0)
    env.state = np.zeros((2, 4))
    assert env.state.dtype == np.float64 and not env.state.any()
    with pytest.raises(ValueError):
        env.state = np.zeros((3, 4))
    with pytest.raises(ValueError):
        env.step(np.array([0, 3]))
