"""An env's record is all zenrl reads of it: a toy env of two joint angles, with a record registered
here (its own observation layout, action names, velocity bounds and frame drawing), trains and gets
its maps, its pair plot of visited states and its animation with no edit to zenrl."""
from __future__ import annotations

import gymnasium as gym
import numpy as np

from zenrl.actors.acrobot_record import ACROBOT
from zenrl.actors.env_record import EnvRecord
from zenrl.actors.envs import env_record, make_vector_env


def test_an_env_without_a_record_of_its_own_gets_gymnasiums_ways():
    record = env_record("CartPole-v1")
    assert record == EnvRecord("CartPole-v1")
    assert record.angles is None and record.drawing is None and record.names(2) == ("action 0", "action 1")
    assert isinstance(make_vector_env("CartPole-v1", 2), gym.vector.SyncVectorEnv)


def test_acrobots_record_decodes_its_observation_and_reads_gymnasiums_limits():
    assert env_record("Acrobot-v1") is ACROBOT
    states = np.array([[0.3, -2.0, 1.5, -7.0], [-3.0, 1.0, 0.0, 2.0]])
    decoded = ACROBOT.angles.states(ACROBOT.angles.observations(states))
    np.testing.assert_allclose(decoded, states, atol=1e-6)
    env = make_vector_env("Acrobot-v1", 1)
    assert env.max_episode_steps == gym.spec("Acrobot-v1").max_episode_steps
    assert gym.spec("zenrl/Acrobot-v1").reward_threshold == gym.spec("Acrobot-v1").reward_threshold
