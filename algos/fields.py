"""A config field and its flag: ``option()`` gives a dataclass field its help, default and check; the
checks, the text ``--help`` and errors show for each, and the check of one field's value.

A field named ``envs_per_actor`` is the flag ``--envs-per-actor`` (``flag_name``); a ConfigError names
the flag. No torch: the command line's parser reads the fields of every algorithm's config.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import field
from typing import Any, Callable


class ConfigError(ValueError):
    """A setting that makes no sense; the message names the flag."""


def positive(x) -> bool:
    return x > 0


def non_negative(x) -> bool:
    return x >= 0


def discount(x) -> bool:
    return 0 < x <= 1


def probability(x) -> bool:
    return 0 <= x <= 1


def open_unit(x) -> bool:
    return 0 < x < 1


def learning_rate(x) -> bool:
    """Adam moves each weight by up to about the rate per step: above 1 a few steps overflow the weights."""
    return 0 < x <= 1


def count_or_auto(x) -> bool:
    return x >= -1


# Actors seed their generators with seed * 100,003 plus offsets that reach about 10^18 over a long run
# (actors/actor.py: actor_seed, RESTART_SEED_STRIDE), and torch's generators take seeds below 2**64;
# 32 bits keep every derived seed inside that, and are what most RL tools accept.
MAX_SEED = 2**32 - 1


def seed_value(x) -> bool:
    return 0 <= x <= MAX_SEED


CHECK_TEXT = {positive: "> 0", non_negative: ">= 0", discount: "in (0, 1]", probability: "in [0, 1]",
              open_unit: "in (0, 1)", learning_rate: "in (0, 1]", count_or_auto: ">= 0, or -1",
              seed_value: f"in [0, {MAX_SEED}]"}


def option(default, help: str, check: Callable[[Any], bool] | None = None, choices: tuple | None = None,
           aliases: tuple[str, ...] = (), most: int | None = None, sizes: tuple[int, int] | None = None):
    """A config field: its default, the help text ``--help`` shows, and what a valid value is.
    ``aliases``: older names of the field, still taken as flags, settings and config.json keys.
    ``most`` and ``sizes`` bound what an actor builds from a config that comes from the network: an
    integer's largest value or a string's most characters, and (most items, largest item) of a
    comma-separated list of sizes."""
    return field(default=default, metadata={"help": help, "check": check, "choices": choices, "aliases": aliases,
                                            "most": most, "sizes": sizes})


def aliases_of(config_cls) -> dict[str, str]:
    """{older name: field name} for every field of ``config_cls`` that was renamed."""
    return {alias: f.name for f in dataclasses.fields(config_cls) for alias in f.metadata.get("aliases", ())}


def flag_name(field_name: str) -> str:
    return "--" + field_name.replace("_", "-")


def parse_hidden(text: str) -> tuple[int, ...]:
    try:
        sizes = tuple(int(s) for s in str(text).split(","))  # "64,,64" is a typo, not two layers
    except ValueError:
        raise ConfigError(f"--hidden {text!r}: give layer sizes as comma-separated integers, e.g. 64,64") from None
    if not sizes or min(sizes) < 1:
        raise ConfigError(f"--hidden {text!r}: need at least one layer, every size >= 1")
    return sizes


def _check_type(f: dataclasses.Field, value) -> None:
    """The field's type, as its default has it: a config from JSON (config.json, or a RunConfig from the
    network) may hold anything, and a check like ``x > 0`` on a string would raise TypeError."""
    kind = type(f.default)
    ok = (isinstance(value, bool) if kind is bool else
          isinstance(value, (int, float)) and not isinstance(value, bool) if kind is float else
          isinstance(value, int) and not isinstance(value, bool) if kind is int else isinstance(value, kind))
    if not ok:
        names = {bool: "true or false", int: "an integer", float: "a number", str: "a string"}
        shown = repr(value) if len(repr(value)) <= 40 else repr(value)[:37] + "..."
        raise ConfigError(f"{flag_name(f.name)} must be {names.get(kind, kind.__name__)}, got {shown}")


def check_field(f: dataclasses.Field, value) -> None:
    """ConfigError naming the flag when ``value`` is not of the field's type, not finite, or not what its
    ``check`` or ``choices`` (``option``) take."""
    check, choices = f.metadata.get("check"), f.metadata.get("choices")
    _check_type(f, value)
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"{flag_name(f.name)} must be a finite number, got {value}")
    if check is not None and not check(value):
        raise ConfigError(f"{flag_name(f.name)} must be {CHECK_TEXT.get(check, 'valid')}, got {value}")
    if choices is not None and value not in choices:
        raise ConfigError(f"{flag_name(f.name)} must be one of {', '.join(choices)}, got {value!r}")
