"""What a run's metrics messages can hold, checked where they enter a process (a callback's, a
TensorBoard writer's, ``zenrl watch`` and ``zenrl record``), beyond being well formed: a stranger's
``env_steps: 1e300`` is finite, yet no run counts that far, and TensorBoard cannot store it as a step.

    limits = metrics_limits(config)          # the run's config as a dict; None: bounds for any run
    check_metrics(message, limits)           # ProtocolError("out_of_range", ...) names the value

Env steps and episodes are bounded by the run's budget: the learner takes no chunk once its env steps
reach ``steps``, so its count ends within one chunk of it, and an actor's own count (which includes
chunks lost with a broken link) gets as much again. Other counts are whole numbers a float64 holds
exactly, rates and times are bounded by what a machine does, and every other value is one a float32
(TensorBoard's scalars) holds.
"""
from __future__ import annotations

from typing import NamedTuple

from .codec import MAX_ACTORS, ProtocolError
from .messages import Metrics

MAX_COUNT = 2**53  # the largest whole number a float64 holds exactly
ANY_RUN_ENV_STEPS = 10**12  # without a config: far beyond any run (a trillion env steps)
MAX_RATE = 1e9  # env steps per second: no machine steps an environment a billion times a second
MAX_WALL_S = 1e9  # seconds: about 32 years
FLOAT32_MAX = 3.4028234663852886e38

ENV_STEP_COUNTS = frozenset({"env_steps", "episodes"})
ACTOR_COUNTS = frozenset({"actors_alive", "actors_silent"})
COUNTS = frozenset({"updates", "weights_version", "dropped_chunks", "rejected", "queue_dropped",
                    "inbox_chunks", "skipped_updates", "rejected_weights", "ignored_weights", "ignored_progress",
                    "ignored_stops", "renumbered", "reconnects", "episode_length"})


class MetricsLimits(NamedTuple):
    max_env_steps: int = ANY_RUN_ENV_STEPS


def metrics_limits(config: dict | None) -> MetricsLimits:
    """The bounds of the run that ``config`` (its config.json, or a TrainConfig's ``to_dict()``) describes;
    with None, bounds that hold for any run."""
    if not config:
        return MetricsLimits()
    try:
        chunk_cells = int(config["chunk_steps"]) * int(config["envs_per_actor"])
        steps = int(config["steps"])
    except (KeyError, TypeError, ValueError):
        return MetricsLimits()
    return MetricsLimits(max_env_steps=min(2 * (steps + chunk_cells), ANY_RUN_ENV_STEPS))


def _bounds(name: str, limits: MetricsLimits) -> tuple[float, float, bool]:
    """(low, high, whole) for the value ``name``."""
    if name in ENV_STEP_COUNTS:
        return 0, limits.max_env_steps, True
    if name in ACTOR_COUNTS:
        return 0, MAX_ACTORS, True
    if name in COUNTS or name.startswith("rejected_"):
        return 0, MAX_COUNT, True
    if name == "policy_version":  # an actor's: -1 until its first weights, which it reports before it acts
        return -1, MAX_COUNT, True
    if name == "steps_per_s":
        return 0, MAX_RATE, False
    if name == "wall_s":
        return 0, MAX_WALL_S, False
    return -FLOAT32_MAX, FLOAT32_MAX, False


def check_metrics(message: Metrics, limits: MetricsLimits) -> Metrics:
    """``message`` if every value is one the run can produce, and a row comes from the learner; else
    ProtocolError ("out_of_range" or "bad_value") naming the first that is not."""
    if message.row and message.role != "learner":
        raise ProtocolError("bad_value", f"a {message.row} row from the {message.role[:20]}: only the learner "
                                         "writes rows")
    for name, value in message.values.items():
        low, high, whole = _bounds(name, limits)
        if not low <= value <= high or (whole and value != int(value)):
            kind = "a whole number " if whole else ""
            raise ProtocolError("out_of_range", f"{name} {value:.6g} is not {kind}in [{low:g}, {high:g}]")
    return message
