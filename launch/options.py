"""Settings made from config dataclasses, so flag, default, help and check live in one place.

The command line (cli/parser.py, whose flags these fields declare) and ``zenrl.train`` convert and
check a setting with the same code: a flag's text and a Python value go through ``convert`` and then
``TrainConfig.validate``.
"""
from __future__ import annotations

import dataclasses
import difflib
import os
import typing

import numpy as np

from zenrl.algos import ALGORITHMS, ConfigError, TrainConfig, get_algorithm
from zenrl.algos.env_kwargs import env_kwargs_text
from zenrl.algos.fields import aliases_of, flag_name


def convert(kind: type, value):
    """``value`` (a flag's text or a Python value) as a setting of type ``kind``; ValueError saying why not."""
    if kind is bool:
        if isinstance(value, bool):
            return value
        raise ValueError(f"must be True or False, got {value!r}")
    if isinstance(value, bool):  # bool is an int to Python, never a count or a rate here
        raise ValueError(f"must be {'an integer' if kind is int else 'a number'}, got {value!r}")
    if isinstance(value, np.generic):  # np.int64(20000), np.float32(0.99)
        value = value.item()
    if isinstance(value, os.PathLike) and kind is str:  # run_dir=pathlib.Path(...)
        value = os.fspath(value)
    if kind is int:
        number = value
        if isinstance(value, str):
            try:
                number = int(value)
            except ValueError:
                number = _float(value, "an integer")  # 1e5 is a fine budget
        if isinstance(number, float) and number.is_integer():
            number = int(number)
        if not isinstance(number, int):
            raise ValueError(f"must be an integer, got {value!r}")
        return number
    if kind is float:
        if isinstance(value, (int, float)):
            return float(value)
        if isinstance(value, str):
            return _float(value, "a number")
        raise ValueError(f"must be a number, got {value!r}")
    if isinstance(value, (tuple, list)):  # hidden=(128, 128) means "128,128"
        if not all(isinstance(v, int) and not isinstance(v, bool) for v in value):
            raise ValueError(f"must be integers, got {value!r}")
        return ",".join(str(v) for v in value)
    if not isinstance(value, str):
        raise ValueError(f"must be a string, got {value!r}")
    return value


def _float(text: str, what: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"must be {what}, got {text!r}") from None


def fits_here(cfg: TrainConfig, actors_here: bool = True) -> TrainConfig:
    """``cfg`` validated, and refused (ConfigError naming the setting, the memory and the limit) when what
    a run of it holds would not fit this machine's memory: its learner's, and its actors' with
    ``actors_here``. Called before any file is written: a setting that cannot fit would otherwise fail at
    its allocation, after config.json."""
    from zenrl.actors.envs import env_info  # Gymnasium: not for the parser, which only declares the flags
    cfg.validate()
    cfg.check_memory(env_info(cfg.env_id, cfg.env_kwargs_dict), actors_here)
    return cfg


def converted_settings(config_cls: type[TrainConfig], settings: dict, source: str = "") -> dict:
    """``settings`` (older names taken too) converted to the fields' types; ConfigError names the first
    one that is not a setting of ``config_cls`` or not of its type, after ``source`` ("--config: ")."""
    hints = typing.get_type_hints(config_cls)
    renamed = aliases_of(config_cls)
    values = {}
    for name, value in settings.items():
        name = name.replace("-", "_")  # a flag's spelling, eps-start, means eps_start
        name = renamed.get(name, name)
        if name not in hints:
            raise ConfigError(source + unknown_setting_message(name, config_cls().algo))
        if name == "hidden" and isinstance(value, (int, np.integer)) and not isinstance(value, bool):
            value = (int(value),)  # hidden=64: one layer of 64
        if name == "env_kwargs" and not isinstance(value, str):  # a dict: its JSON text
            try:
                value = env_kwargs_text(value)
            except ValueError as exc:
                raise ConfigError(f"{source}{exc}") from None
        try:
            values[name] = convert(hints[name], value)
        except ValueError as exc:
            raise ConfigError(f"{source}{flag_name(name)} {exc}") from None
    return values


def config_from_settings(algo: str, settings: dict) -> TrainConfig:
    """The validated config of ``algo`` with ``settings`` (names with underscores, as Python values or
    as a flag's text) over its defaults, one that fits this machine (``fits_here``); ConfigError names
    the first setting that is wrong."""
    config_cls = get_algorithm(algo).config
    values = converted_settings(config_cls, settings)
    if values.get("algo", algo) != algo:
        raise ConfigError(f"--algo given twice: {algo!r} and {values['algo']!r}")
    return fits_here(config_cls(**values))


# Names a Stable-Baselines3 user types, and zenrl's settings for them (those ``algo`` has are named)
SB3_NAMES = {"env": ("env_id",), "total_timesteps": ("steps",), "verbose": ("quiet",), "n_epochs": ("epochs",),
             "clip_range": ("clip_eps",), "n_steps": ("batch_steps",), "buffer_size": ("replay_size",),
             "learning_rate": ("lr", "actor_lr", "critic_lr"), "net_arch": ("hidden",), "policy_kwargs": ("hidden",),
             "exploration_initial_eps": ("eps_start",), "exploration_final_eps": ("eps_end",)}
# Options of zenrl train and zenrl.train that are no setting of the config (they change no learning)
DISPLAY_OPTIONS = ("quiet",)


def closest_settings(name: str, algo: str) -> list[str]:
    """``algo``'s settings that ``name`` was probably meant as: Stable-Baselines3's name for one, or the
    closest spellings (difflib)."""
    names = [f.name for f in dataclasses.fields(get_algorithm(algo).config)]
    if name in SB3_NAMES:
        return [n for n in SB3_NAMES[name] if n in names or n in DISPLAY_OPTIONS]
    return difflib.get_close_matches(name, names + list(aliases_of(get_algorithm(algo).config)), n=2, cutoff=0.7)


def did_you_mean(name: str, algo: str) -> str:
    """"; did you mean --env-id?" for a name that is close to settings of ``algo``, else ""."""
    close = closest_settings(name, algo)
    return f"; did you mean {' or '.join(flag_name(n) for n in close)}?" if close else ""


def unknown_setting_message(name: str, algo: str) -> str:
    """Why ``name`` is no setting of ``algo``, and what is: the algorithms that have it, and ``algo``'s own
    settings of the same kind (``--lr`` on PPO: its ``--actor-lr`` and ``--critic-lr``), or the settings of
    ``algo`` it is closest to (``--gama``: ``--gamma``; ``--env``, Stable-Baselines3's name: ``--env-id``)."""
    owners = [a.name for a in ALGORITHMS.values() if name in {f.name for f in dataclasses.fields(a.config)}]
    if not owners:
        return (f"{flag_name(name)}: no such setting{did_you_mean(name, algo)} (zenrl train --algo {algo} --help "
                "lists them)")
    kind = (name.split("_")[-1], typing.get_type_hints(get_algorithm(owners[0]).config)[name])
    own = [flag_name(f) for f, hint in typing.get_type_hints(get_algorithm(algo).config).items()
           if f != name and (f.split("_")[-1], hint) == kind]
    instead = f"; {algo} has {' and '.join(own)}" if own else ""
    return f"{flag_name(name)} is a setting of {' and '.join(owners)}, not of {algo}{instead}"


def config_from_dict(values: dict) -> TrainConfig:
    """A config of the right algorithm from config.json or a RunConfig message; unknown keys are refused."""
    algorithm = get_algorithm(str(values.get("algo", "")))
    renamed = aliases_of(algorithm.config)
    values = {renamed.get(k, k): v for k, v in values.items()}  # a config.json written before a rename
    names = {f.name for f in dataclasses.fields(algorithm.config)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise ValueError(f"unknown config keys for {algorithm.name}: {', '.join(unknown)}")
    return algorithm.config(**values)
