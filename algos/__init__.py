"""The algorithms, registered by name: each one's config and the names of its acting and learning halves.

An algorithm is a config module (``<name>_config.py``: its hyperparameters, flags and defaults) and a
module with its acting half, learning half and losses (``<name>.py``, which imports torch). Adding one
means adding both files and one record to ALGORITHMS. This package imports only the configs, so reading
the registry, as the command line's parser does for every algorithm's flags, imports no torch; a record's
``make_policy`` and ``make_updater`` import the algorithm's module when first called (``built_by``).
"""
from __future__ import annotations

from .ac_config import ACConfig
from .algorithm import Algorithm, built_by, chunks_per_batch
from .config import TrainConfig
from .dqn_config import DQNConfig
from .fields import ConfigError
from .ppo_config import PPOConfig
from .qrdqn_config import QRDQNConfig
from .reinforce_config import ReinforceConfig, chunks_in_flight


def one_chunk(cfg: TrainConfig) -> int:
    """An off-policy updater's share of the credit window: one chunk, over all actors."""
    return 1


ALGORITHMS: dict[str, Algorithm] = {a.name: a for a in (
    Algorithm(name="dqn", config=DQNConfig, make_policy=built_by("dqn", "QPolicy"),
              make_updater=built_by("dqn", "DQNUpdater"), chunks_per_update=one_chunk,
              summary="DQN: replay, epsilon-greedy, target network, Double-DQN and 3-step targets, Huber loss",
              headline_metrics=(("epsilon", "eps"),), count_metrics=("gradient_steps", "replay_size")),
    Algorithm(name="reinforce", config=ReinforceConfig, make_policy=built_by("networks", "CategoricalPolicy"),
              make_updater=built_by("reinforce", "ReinforceUpdater"), chunks_per_update=chunks_in_flight,
              summary="REINFORCE: Monte Carlo policy gradient on whole episodes, entropy bonus, optional value "
                      "baseline",
              headline_metrics=(("entropy", "entropy"),), count_metrics=("silent_batches",)),
    Algorithm(name="ac", config=ACConfig, make_policy=built_by("networks", "CategoricalPolicy"),
              make_updater=built_by("ac", "ACUpdater"), chunks_per_update=chunks_per_batch,
              summary="vanilla actor-critic: TD(0) critic, TD-error advantage, separate networks and learning rates",
              headline_metrics=(("entropy", "entropy"),)),
    Algorithm(name="ppo", config=PPOConfig, make_policy=built_by("networks", "CategoricalPolicy"),
              make_updater=built_by("ppo", "PPOUpdater"), chunks_per_update=chunks_per_batch,
              summary="PPO: clipped surrogate, GAE(lambda), minibatch epochs",
              headline_metrics=(("entropy", "entropy"),)),
    Algorithm(name="qrdqn", config=QRDQNConfig, make_policy=built_by("qrdqn", "QuantilePolicy"),
              make_updater=built_by("qrdqn", "QRDQNUpdater"), chunks_per_update=one_chunk,
              summary="QR-DQN: DQN's replay, exploration, target network and 3-step targets, learning N quantiles of "
                      "each action's return with the quantile Huber loss",
              headline_metrics=(("epsilon", "eps"),), count_metrics=("gradient_steps", "replay_size")),
)}


def get_algorithm(name: str) -> Algorithm:
    try:
        return ALGORITHMS[name]
    except KeyError:
        raise ConfigError(f"--algo {name!r}: choose one of {', '.join(ALGORITHMS)}") from None


__all__ = ["ALGORITHMS", "Algorithm", "ConfigError", "TrainConfig", "get_algorithm"]
