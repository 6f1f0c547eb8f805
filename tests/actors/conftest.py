"""The fixtures the actors tests share."""
from __future__ import annotations

import gymnasium as gym
import pytest


@pytest.fixture
def registered():
    """Registers env ids for one test, and forgets them after it."""
    ids = []

    def register(env_id: str, entry_point) -> str:
        gym.register(env_id, entry_point=entry_point, max_episode_steps=500, reward_threshold=-100.0)
        ids.append(env_id)
        return env_id
    yield register
    for env_id in ids:
        gym.registry.pop(env_id, None)
