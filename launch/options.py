"""Command-line flags made from config dataclasses, so flag, default, help and check live in one place."""
from __future__ import annotations

import argparse
import dataclasses
import typing

from zenrl.algos import ALGORITHMS, TrainConfig, get_algorithm
from zenrl.algos.config import flag_name


def add_config_flags(parser: argparse.ArgumentParser, config_cls: type[TrainConfig],
                     skip: tuple[str, ...] = ()) -> None:
    hints = typing.get_type_hints(config_cls)
    for f in dataclasses.fields(config_cls):
        if f.name in skip:
            continue
        kind = hints[f.name]
        help_text = f.metadata.get("help", "")
        if kind is bool:
            parser.add_argument(flag_name(f.name), dest=f.name, default=f.default,
                                action=argparse.BooleanOptionalAction, help=help_text)
            continue
        choices = f.metadata.get("choices")
        if f.name == "algo":
            choices = tuple(ALGORITHMS)
        parser.add_argument(flag_name(f.name), dest=f.name, type=kind, default=f.default, choices=choices,
                            metavar=None if choices else f.name.upper(), help=f"{help_text} (default: %(default)s)")


def algo_from_argv(argv: list[str], default: str = "ppo") -> str:
    """The --algo value, read before the full parser exists, because it decides the other defaults."""
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--algo", default=default)
    known, _ = pre.parse_known_args(argv)
    return known.algo


def config_from_args(args: argparse.Namespace, config_cls: type[TrainConfig]) -> TrainConfig:
    names = {f.name for f in dataclasses.fields(config_cls)}
    return config_cls(**{k: v for k, v in vars(args).items() if k in names})


def config_from_dict(values: dict) -> TrainConfig:
    """A config of the right algorithm from config.json or a RunConfig message; unknown keys are refused."""
    algorithm = get_algorithm(str(values.get("algo", "")))
    names = {f.name for f in dataclasses.fields(algorithm.config)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise ValueError(f"unknown config keys for {algorithm.name}: {', '.join(unknown)}")
    return algorithm.config(**values)
