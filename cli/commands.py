"""``zenrl``: train, or run the learner and actor roles separately on several machines.

``main`` parses the command line (``parser.build_parser``), checks the connection flags every command
shares, and calls the subcommand's handler (``HANDLERS``). A handler only turns flags into a call of
the module that does the work (launch/train.py, roles.py and watch.py, figures.py and experiments.py
beside this one, zenrl.api) and prints what that returns; errors become one line and exit code 2.

A handler imports the module it calls, and nothing the parser needs imports torch, gymnasium, pandas
or matplotlib (the registry holds the algorithms' configs, whose modules import no torch), so
``zenrl --help`` and a command's ``--help`` answer at once, and each command loads only what it runs.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from zenrl.algos import ConfigError, get_algorithm
from zenrl.launch.errors import TrainingError, already_said
from zenrl.launch.options import unknown_setting_message
from zenrl.launch.quiet import quiet_output
from zenrl.launch.report import print_result
from zenrl.launch.signals import STOP_SIGNAL_NAMES
from zenrl.protocol.session import DEFAULT_LISTEN, Unreachable

from .parser import build_parser, config_from_args, settings_file


def train_command(args: argparse.Namespace, argv: list[str]) -> None:
    from zenrl.actors.envs import register_passed_envs
    from zenrl.launch.train import train
    register_passed_envs()  # a grid's run: an env id its caller registered in its own process
    if args.resume:
        from zenrl.launch.resume import check_resume_settings, display_settings, resume_config
        given = [t.split("=")[0] for t in argv[1:] if t.startswith("--")]
        check_resume_settings(given, flag_style=True)
        cfg = resume_config(args.resume, args.steps if "--steps" in given else None, display_settings(given, args))
    else:
        cfg = config_from_args(args, get_algorithm(args.algo).config)
    with quiet_output(args.quiet):
        summary = train(cfg, resume=bool(args.resume), overwrite=args.overwrite)
    if args.json or not args.quiet:
        print_result(summary, as_json=args.json)


def learner_command(args: argparse.Namespace, _argv: list[str]) -> None:
    from zenrl.launch.roles import standalone_learner
    cfg = config_from_args(args, get_algorithm(args.algo).config)
    with quiet_output(args.quiet):
        summary = standalone_learner(cfg, args.listen, args.connect)
    if not args.quiet:
        print_result(summary)
    if summary["stopped_by"] in STOP_SIGNAL_NAMES:  # exit 130, as zenrl train does when a signal stops it
        raise KeyboardInterrupt(summary["stopped_by"])


def actor_command(args: argparse.Namespace, _argv: list[str]) -> None:
    from zenrl.launch.roles import standalone_actor
    with quiet_output(args.quiet):
        standalone_actor(args.connect, args.run_id, args.actor_id, args.zenoh_config, args.give_up_after)


def eval_command(args: argparse.Namespace, _argv: list[str]) -> None:
    from zenrl.api import evaluate_saved  # pandas and the API load only for the commands that use them
    result = evaluate_saved(args.path, args.episodes, args.env_id, args.seed, "best" if args.best else "final")
    print(json.dumps(result, sort_keys=True) if args.json else
          f"[{result['algo']}] {result['env_id']}: greedy return {result['mean']:.1f} +/- {result['std']:.1f} "
          f"(min {result['min']:.0f}, max {result['max']:.0f}) over {result['episodes']} episodes, "
          f"policy at {result['env_steps']:,} env steps")


def watch_command(args: argparse.Namespace, _argv: list[str]) -> None:
    from zenrl.launch.watch import watch, watch_target
    run_id, connect = watch_target(args.run_id, args.connect)
    watch(connect, run_id, args.json, args.duration, args.zenoh_config or None)


def record_command(args: argparse.Namespace, _argv: list[str]) -> None:
    from zenrl.launch.watch import record, tensorboard_target, watch_target
    if not args.out and not args.tensorboard:
        raise ConfigError("zenrl record needs --out FILE.csv, --tensorboard DIR, or both")
    run_id, connect = watch_target(args.run_id, args.connect)
    logdir, config = tensorboard_target(args.run_id, run_id, args.tensorboard) if args.tensorboard else (None, None)
    values = record(connect, run_id, Path(args.out) if args.out else None, args.duration, args.zenoh_config or None,
                    logdir, config)
    where = " and ".join([*([f"appended to {args.out}"] if args.out else []),
                          *([f"written for TensorBoard to {logdir}"] if logdir else [])])
    print(f"zenrl record: {values} values {where}", file=sys.stderr)
    if not values:
        print(f"zenrl record: warning: no metrics of run {run_id} arrived from {connect or DEFAULT_LISTEN}: is the "
              "run id right, and its learner reachable there?", file=sys.stderr)


def figures_command(args: argparse.Namespace, _argv: list[str]) -> None:
    from .figures import run_figures  # matplotlib loads only for the commands that draw
    run_figures(args)


def experiments_command(args: argparse.Namespace, _argv: list[str]) -> None:
    from .experiments import run_experiments
    run_experiments(args)


def router_command(args: argparse.Namespace, _argv: list[str]) -> None:
    from zenrl.launch.roles import run_router
    run_router(args.listen, args.zenoh_config or None, args.duration)


HANDLERS = {"train": train_command, "learner": learner_command, "actor": actor_command, "eval": eval_command,
            "watch": watch_command, "record": record_command, "plot": figures_command, "explore": figures_command,
            "render": figures_command, "compare": experiments_command, "sweep": experiments_command,
            "router": router_command}


def main(argv: list[str] | None = None) -> int:
    try:
        return run_command(list(sys.argv[1:] if argv is None else argv))
    except KeyboardInterrupt:  # from building the parser to the end of a handler that has not caught it
        print("zenrl: interrupted", file=sys.stderr)
        return 130


def run_command(argv: list[str]) -> int:
    try:
        file_settings = settings_file(argv) if argv[:1] in (["train"], ["learner"]) else {}
        parser = build_parser(argv, file_settings)
    except ValueError as exc:  # ConfigError and RunFileError too
        print(f"zenrl: error: {exc}", file=sys.stderr)
        return 2
    args, unknown = parser.parse_known_args(argv)
    flags = [token for token in unknown if token.startswith("--")]
    if flags and args.command in ("train", "learner"):  # say which algorithm has it, if one does
        name = flags[0][2:].split("=")[0].replace("-", "_")
        print(f"zenrl: error: {unknown_setting_message(name, args.algo)}", file=sys.stderr)
        return 2
    if unknown:
        parser.error(f"unrecognized arguments: {' '.join(unknown)}")
    try:
        from zenrl.launch.rundir import check_endpoint, check_zenoh_config
        check_zenoh_config(getattr(args, "zenoh_config", "") or "")  # before any session or process starts
        for flag in ("listen", "connect"):
            check_endpoint(f"--{flag}", getattr(args, flag, "") or "")
        HANDLERS[args.command](args, argv)
    except (ConfigError, ValueError, TrainingError, Unreachable) as exc:
        if not already_said(exc):
            print(f"zenrl: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
