"""The algorithms: each file holds one algorithm's config, acting half and learning half.

Adding an algorithm means adding its file and one line to ALGORITHMS. Importing this package imports
every algorithm file, and the command line's parser does that for the flags of each config, so an
algorithm file imports no torch when it is imported: it names torch with ``lazy_import("torch")`` and
builds its networks from networks.py, which loads on first use (lazy.py, base.py).
"""
from __future__ import annotations

from . import ac, dqn, ppo, qrdqn, reinforce
from .base import Algorithm
from .config import ConfigError, TrainConfig

ALGORITHMS: dict[str, Algorithm] = {a.name: a for a in (dqn.ALGORITHM, reinforce.ALGORITHM, ac.ALGORITHM,
                                                         ppo.ALGORITHM, qrdqn.ALGORITHM)}


def get_algorithm(name: str) -> Algorithm:
    try:
        return ALGORITHMS[name]
    except KeyError:
        raise ConfigError(f"--algo {name!r}: choose one of {', '.join(ALGORITHMS)}") from None


__all__ = ["ALGORITHMS", "Algorithm", "ConfigError", "TrainConfig", "get_algorithm"]
