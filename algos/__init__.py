"""The algorithms: each file holds one algorithm's config, acting half and learning half.

Adding an algorithm means adding its file and one line to ALGORITHMS.
"""
from __future__ import annotations

from . import ac, dqn, ppo, reinforce
from .base import Algorithm
from .config import ConfigError, TrainConfig

ALGORITHMS: dict[str, Algorithm] = {a.name: a for a in (dqn.ALGORITHM, reinforce.ALGORITHM, ac.ALGORITHM,
                                                         ppo.ALGORITHM)}


def get_algorithm(name: str) -> Algorithm:
    try:
        return ALGORITHMS[name]
    except KeyError:
        raise ConfigError(f"--algo {name!r}: choose one of {', '.join(ALGORITHMS)}") from None


__all__ = ["ALGORITHMS", "Algorithm", "ConfigError", "TrainConfig", "get_algorithm"]
