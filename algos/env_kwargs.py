"""``--env-kwargs``: keyword arguments for ``gymnasium.make`` (an env's own parameters, its time limit).

A run keeps them as the text of a JSON object (config.json's ``env_kwargs``), so that the config stays
flat and an actor on another machine gets them in its RunConfig as one bounded string. Whoever builds
an env from them checks them first (``parse_env_kwargs``, from ``TrainConfig.validate``): an object of
at most MOST_KEYS names, each value a number, a string, a boolean, null or a short list of those, and
for zenrl's own Acrobot only what it honours.
"""
from __future__ import annotations

import json
import math

MOST_CHARS = 2048  # of the JSON text: what an actor accepts in a RunConfig
MOST_KEYS = 32
MOST_LIST = 64  # items of a list value
MOST_NUMBER = 10**12  # the largest integer value, as every count setting
MOST_EPISODE_STEPS = 10**6  # max_episode_steps: the learner checks every episode against it
# zenrl's batched Acrobot (actors/acrobot.py) takes its time limit and nothing else. These restate what the
# env records of actors/ say, which this layer cannot import (test_env_kwargs.py holds them to the records)
ACROBOT_IDS = ("Acrobot-v1", "zenrl/Acrobot-v1")
ACROBOT_KEYS = ("max_episode_steps",)
FLAG = "--env-kwargs"


def env_kwargs_text(value) -> str:
    """The JSON text of ``value``, a dict from Python (``env_kwargs={"max_episode_steps": 1000}``), or
    the text itself; ValueError naming the flag when a dict cannot be JSON (a key that is not a string,
    NaN, an object)."""
    if isinstance(value, str):
        return value
    if not isinstance(value, dict):
        raise ValueError(f"{FLAG} must be a dict (or a JSON object's text), got {_shown(value)}")
    if not all(isinstance(key, str) for key in value):
        raise ValueError(f"{FLAG}: every key must be a string, got {_shown(list(value))}")
    try:
        return json.dumps(value, sort_keys=True, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{FLAG} must be JSON-serialisable ({exc})") from None


def parse_env_kwargs(text: str, env_id: str) -> dict:
    """The keyword arguments in ``text`` ("" and "{}" are none), checked for ``env_id``; ValueError in
    one line naming the flag and what is wrong."""
    if not text.strip():
        return {}
    if len(text) > MOST_CHARS:
        raise ValueError(f"{FLAG} is {len(text)} characters long, more than an actor accepts (at most {MOST_CHARS})")
    try:
        kwargs = json.loads(text, parse_constant=_no_constant)
    except (ValueError, RecursionError) as exc:
        raise ValueError(f"{FLAG} {_shown(text)} is not JSON ({' '.join(str(exc).split())[:80]})") from None
    if not isinstance(kwargs, dict):
        raise ValueError(f"{FLAG} must be a JSON object of keyword arguments, got {_shown(text)}")
    if len(kwargs) > MOST_KEYS:
        raise ValueError(f"{FLAG} has {len(kwargs)} keys, more than {MOST_KEYS}")
    for key, value in kwargs.items():
        if not key.isidentifier():
            raise ValueError(f"{FLAG}: {_shown(key)} is not a keyword argument's name")
        _check_value(key, value)
    _check_for_env(kwargs, env_id)
    return kwargs


def _check_value(key: str, value) -> None:
    items = value if isinstance(value, list) else [value]
    if isinstance(value, list) and len(value) > MOST_LIST:
        raise ValueError(f"{FLAG} {key}: a list of {len(value)} items, more than {MOST_LIST}")
    for item in items:
        if not (item is None or isinstance(item, (bool, int, float, str))):
            raise ValueError(f"{FLAG} {key}: values are numbers, strings, booleans, null or lists of them, "
                             f"got {_shown(value)}")
        if isinstance(item, (int, float)) and not isinstance(item, bool) and \
                (not math.isfinite(item) or abs(item) > MOST_NUMBER):
            raise ValueError(f"{FLAG} {key}: {item} is beyond {MOST_NUMBER:.0e}")
        if isinstance(item, str) and len(item) > 256:
            raise ValueError(f"{FLAG} {key}: a string of {len(item)} characters, more than 256")


def _check_for_env(kwargs: dict, env_id: str) -> None:
    steps = kwargs.get("max_episode_steps")
    if "max_episode_steps" in kwargs and (isinstance(steps, bool) or not isinstance(steps, int)
                                          or not 1 <= steps <= MOST_EPISODE_STEPS):
        raise ValueError(f"{FLAG} max_episode_steps must be an integer in [1, {MOST_EPISODE_STEPS}], got "
                         f"{_shown(steps)}")
    if "render_mode" in kwargs:
        raise ValueError(f"{FLAG} render_mode: actors do not render; zenrl render animates a saved policy")
    if env_id in ACROBOT_IDS:
        other = sorted(set(kwargs) - set(ACROBOT_KEYS))
        if other:
            raise ValueError(f"{FLAG}: zenrl's {env_id} takes only {', '.join(ACROBOT_KEYS)}, not {', '.join(other)}")


def _no_constant(name: str):
    raise ValueError(f"{name} is not a number JSON allows")


def _shown(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."
