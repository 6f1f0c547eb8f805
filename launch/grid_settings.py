"""The settings of a grid of training runs: ``zenrl compare`` (algorithms) and ``zenrl sweep`` (settings
of one algorithm), every combination checked before anything runs, and where each run of it lives.

    settings = compare_settings(["dqn", "ppo"])                   # or sweep_settings("ppo", ["clip_eps=0.1,0.2"])
    settings = grid_settings("dqn", {"gamma": [0.99, 0.9]})       # zenrl.sweep's grid of Python values
    run_dir_of(out_dir, settings[0], seed=0)                      # OUT/runs/<setting>-seed<k>

grid.py trains them, grid_tables.py tabulates what they reached.
"""
from __future__ import annotations

import dataclasses
import time
import typing
from argparse import ArgumentTypeError
from itertools import product
from pathlib import Path
from typing import NamedTuple

import numpy as np

from zenrl.algos import ConfigError, TrainConfig, get_algorithm
from zenrl.algos.fields import flag_name

from .options import converted_settings, fits_here, unknown_setting_message
from .seeds import parse_seeds

RESERVED = ("algo", "seed", "run_dir", "run_id", "mode")  # what a grid sets itself, or for every run alike


class Setting(NamedTuple):
    name: str  # what the report calls it: "ppo", or "ppo clip_eps=0.1"
    algo: str
    overrides: dict

    @property
    def slug(self) -> str:
        return self.name.replace(" ", "_").replace("=", "-").replace(",", "_")

    def config(self, seed: int, run_dir: Path, **common) -> TrainConfig:
        cfg = get_algorithm(self.algo).config(**{**common, **self.overrides, "seed": seed, "run_dir": str(run_dir),
                                                 "run_id": f"{self.slug}-s{seed}"[:64].replace("/", "_")})
        return fits_here(cfg)  # every run of the grid held to what this machine's memory holds, as train is


def compare_settings(algos: list[str]) -> list[Setting]:
    if not algos:
        raise ConfigError("--algos names no algorithm; give e.g. dqn,reinforce,ac,ppo")
    if len(set(algos)) < len(algos):
        raise ConfigError(f"--algos {','.join(algos)} names an algorithm twice")
    for algo in algos:
        get_algorithm(algo)  # raises for an unknown name
    return [Setting(algo, algo, {}) for algo in algos]


def sweep_settings(algo: str, assignments: list[str]) -> list[Setting]:
    """``["lr=1e-3,3e-4", "hidden=64,64"]``: every combination of the listed values. A value list is
    split on commas, except for ``hidden``, whose value is itself a comma list: separate its
    alternatives with ``/`` (``hidden=64,64/128,128``)."""
    config_cls = get_algorithm(algo).config
    fields = {f.name: f for f in dataclasses.fields(config_cls)}
    hints = typing.get_type_hints(config_cls)
    axes: list[tuple[str, list]] = []
    for assignment in assignments:
        name, _, values = assignment.partition("=")
        name = name.strip().lstrip("-").replace("-", "_")
        if name and name not in fields and values:
            raise ConfigError(f"--set {assignment!r}: {unknown_setting_message(name, algo)}")
        if name not in fields or not values:
            raise ConfigError(f"--set {assignment!r}: expected NAME=V1,V2,... with NAME one of {algo}'s settings "
                              f"(e.g. {', '.join(sorted(fields)[:6])}, ...)")
        if name in (axis for axis, _ in axes):
            raise ConfigError(f"--set {name} given twice; list its values once: --set {name}=V1,V2")
        if name in RESERVED:
            raise ConfigError(f"--set {name}: set by the sweep itself")
        raw = values.split("/") if name == "hidden" else values.split(",")
        axes.append((name, [_parse(hints[name], v.strip(), name) for v in raw]))
    return grid_of(algo, axes)


def grid_settings(algo: str, grid: dict) -> list[Setting]:
    """``{"gamma": [0.99, 0.9], "hidden": [(64, 64), (128, 128)]}``: every combination of the listed
    values, each a Python value or a flag's text, converted and checked as ``zenrl.train`` does."""
    config_cls = get_algorithm(algo).config
    if not isinstance(grid, dict) or not grid:
        raise ConfigError(f"the grid must be a dict of {algo}'s settings and their values, e.g. "
                          "{'gamma': [0.99, 0.9]}")
    axes: list[tuple[str, list]] = []
    for name, values in grid.items():
        name = str(name).replace("-", "_")
        if name in RESERVED:
            raise ConfigError(f"{flag_name(name)}: set by the sweep itself")
        if isinstance(values, (str, bytes)) or not hasattr(values, "__iter__") or not list(values):
            raise ConfigError(f"{flag_name(name)}: give a list of values to sweep, got {values!r}")
        axes.append((name, [converted_settings(config_cls, {name: value})[name] for value in values]))
    return grid_of(algo, axes)


def grid_of(algo: str, axes: list[tuple[str, list]]) -> list[Setting]:
    """One Setting per combination of the axes' values, each checked now, before anything runs."""
    settings = []
    for combination in product(*(values for _, values in axes)):
        overrides = dict(zip((name for name, _ in axes), combination))
        label = " ".join(f"{name}={value}" for name, value in overrides.items())
        setting = Setting(f"{algo} {label}", algo, overrides)
        if setting.slug in {s.slug for s in settings}:
            raise ConfigError(f"{label} is in the grid twice: list each value once")
        setting.config(0, Path("unused"))  # refuse a bad value now, before anything runs
        settings.append(setting)
    return settings


def _parse(kind, text: str, name: str):
    try:
        if kind is bool:
            if text.lower() not in ("true", "false", "1", "0", "yes", "no"):
                raise ValueError(text)
            return text.lower() in ("true", "1", "yes")
        return kind(text)
    except ValueError:
        raise ConfigError(f"{flag_name(name)}: {text!r} is not a {kind.__name__}") from None


def run_dir_of(out_dir: Path, setting: Setting, seed: int) -> Path:
    return Path(out_dir) / "runs" / f"{setting.slug}-seed{seed}"


def seed_list(seeds: int | str | list[int]) -> list[int]:
    """Seeds 0..seeds-1, the seeds listed, or a seeds text as the command line takes it (``parse_seeds``);
    refused unless there is at least one, each >= 0."""
    if isinstance(seeds, str):
        try:
            return parse_seeds(seeds)
        except ArgumentTypeError as exc:
            raise ConfigError(f"seeds {exc}") from None
    if isinstance(seeds, bool) or not isinstance(seeds, (int, np.integer, list, tuple, range)):
        raise ConfigError(f"seeds must be a count, a list of seeds or a text such as '5-9', got {seeds!r}")
    if isinstance(seeds, (int, np.integer)):
        if seeds < 1:
            raise ConfigError(f"seeds must be a count of at least 1, got {seeds}")
        return list(range(int(seeds)))
    listed = list(seeds)
    if not listed or any(isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 0 for s in listed) \
            or len(set(listed)) < len(listed):
        raise ConfigError(f"seeds must list distinct whole numbers >= 0, got {seeds!r}")
    return [int(s) for s in listed]


def default_out(command: str) -> Path:
    return Path(f"reports/{command}-{time.strftime('%Y%m%d-%H%M%S')}")

