"""``zenrl``: train, or run the learner and actor roles separately on several machines.

``build_parser`` declares every subcommand and its flags; each subcommand's parser carries its handler
(``HANDLERS``, through ``set_defaults(func=...)``), and ``main`` parses, checks the connection flags
every command shares, and calls it. A handler only turns flags into a call of the module that does
the work (launch/train.py, roles.py, watch.py, figures.py, experiments.py, zenrl.api) and prints
what that returns; errors become one line and exit code 2.

A handler imports the module it calls, and nothing the parser needs imports torch, gymnasium, pandas
or matplotlib (the registry holds the algorithms' configs, whose modules import no torch), so
``zenrl --help`` and a command's ``--help`` answer at once, and each command loads only what it runs.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from zenrl import __version__
from zenrl.algos import ALGORITHMS, ConfigError, get_algorithm
from zenrl.protocol.session import DEFAULT_LISTEN, Unreachable

from .errors import TrainingError, already_said
from .options import (
    HelpFormatter,
    OneLineParser,
    add_config_flags,
    algo_from_argv,
    config_from_args,
    settings_defaults,
    unknown_setting_message,
)
from .quiet import quiet_output
from .report import print_result
from .signals import STOP_SIGNAL_NAMES

# How long ``zenrl actor`` waits for its learner's config. It cannot tell a run that has not started
# from one that has ended (a learner's messages reach only the sessions there as it sends them), so the
# wait has a deadline, and the message at its end says both.
GIVE_UP_AFTER_S = 600.0

ROLE_FLAGS = ("mode", "listen")  # decided by the subcommand, not by flags
QUIET_HELP = ("print nothing but errors and warnings: no progress, no banner, no result block (the run's files "
              "hold it all)")


def settings_file(argv: list[str]) -> dict:
    """The settings of ``--config FILE`` (a JSON object of settings, or a run's config.json), read before
    the parser exists because they are its defaults. A run's own identity (run_dir, run_id, listen)
    is left out: the settings start a new run."""
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--config", default="")
    known, _ = pre.parse_known_args(argv)
    if not known.config:
        return {}
    from zenrl.learner.run_files import read_json
    values = read_json(Path(known.config))
    return {k: v for k, v in values.items() if k not in ("run_dir", "run_id", "listen")}


def build_parser(argv: list[str], file_settings: dict | None = None) -> argparse.ArgumentParser:
    file_settings = file_settings or {}
    algo = algo_from_argv(argv, default=str(file_settings.get("algo", "ppo")))
    config_cls = ALGORITHMS[algo].config if algo in ALGORITHMS else ALGORITHMS["ppo"].config
    defaults = settings_defaults(config_cls, file_settings)
    parser = OneLineParser(prog="zenrl", description="Distributed actor-learner deep RL over Eclipse Zenoh. "
                                     "Algorithms: " + "; ".join(a.summary for a in ALGORITHMS.values()))
    parser.add_argument("--version", action="version", version=f"zenrl {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def command(name: str, help: str, **kwargs) -> argparse.ArgumentParser:
        cmd = commands.add_parser(name, help=help, formatter_class=HelpFormatter, **kwargs)
        cmd.set_defaults(func=HANDLERS[name])
        return cmd

    train_cmd = command("train", "train (learner and actors) and print the result",
                        description=f"Flags and defaults shown are those of --algo {config_cls().algo}"
                                    + (" and --config" if file_settings else "") + ".")
    add_config_flags(train_cmd, config_cls, skip=("listen",), defaults=defaults)
    train_cmd.add_argument("--listen", default="", help=f"learner endpoint in processes mode (default "
                                                         f"{DEFAULT_LISTEN}, or a free port if that is taken)")
    train_cmd.add_argument("--config", default="", metavar="FILE.json",
                           help="take settings from a JSON file (a run's config.json, or an object of settings); "
                                "flags override it")
    train_cmd.add_argument("--overwrite", action="store_true",
                           help="replace the run in --run-dir if there is one (without it, such a directory is "
                                "refused)")
    train_cmd.add_argument("--resume", default="", metavar="RUN_DIR",
                           help="continue the run in RUN_DIR from its checkpoint, with its own config.json; "
                                "--steps N (above the steps it has done) extends its budget")
    train_cmd.add_argument("--json", action="store_true", help="end with the whole summary as JSON instead of "
                                                                "the result block")
    train_cmd.add_argument("--quiet", action="store_true", help=QUIET_HELP + "; with --json, only the summary")

    learner_cmd = command("learner", "run only the learner, for actors on other machines")
    add_config_flags(learner_cmd, config_cls, skip=ROLE_FLAGS, defaults=defaults)
    learner_cmd.add_argument("--config", default="", metavar="FILE.json", help="take settings from a JSON file")
    learner_cmd.add_argument("--quiet", action="store_true", help=QUIET_HELP)
    learner_cmd.add_argument("--listen", default=DEFAULT_LISTEN, help="endpoint actors connect to")
    learner_cmd.add_argument("--connect", default="", help="also connect to this endpoint (a zenrl router that "
                                                           "actors and watchers use)")

    actor_cmd = command("actor", "run one actor against a learner; it takes the run's config from the learner")
    actor_cmd.add_argument("--connect", default=DEFAULT_LISTEN, help="the learner's endpoint")
    actor_cmd.add_argument("--run-id", required=True, help="the run to join")
    actor_cmd.add_argument("--actor-id", type=int, default=0, help="unique per actor in the run")
    actor_cmd.add_argument("--zenoh-config", default="", help="a Zenoh JSON5 config file to start from")
    actor_cmd.add_argument("--give-up-after", "--wait", dest="give_up_after", type=float, default=GIVE_UP_AFTER_S,
                           metavar="S", help="give up after this many seconds without hearing the learner: a run "
                                             "that has not started looks the same as one that has ended")
    actor_cmd.add_argument("--quiet", action="store_true", help="print nothing but errors and warnings")
    eval_cmd = command("eval", "evaluate a saved policy greedily")
    eval_cmd.add_argument("path", metavar="RUN_DIR|CHECKPOINT")
    eval_cmd.add_argument("--episodes", type=int, default=100, help="greedy episodes, each in its own env")
    eval_cmd.add_argument("--env-id", default="", help="evaluate on another env with the same spaces "
                                                       "(default: the run's)")
    eval_cmd.add_argument("--seed", type=int, default=None, help="evaluation seed (default: the run's)")
    eval_cmd.add_argument("--json", action="store_true", help="print the result as JSON")
    eval_cmd.add_argument("--best", action="store_true", help="the run's best.pt: the policy of its best periodic "
                                                              "evaluation (a run keeps one with --eval-every)")

    for name, text in (("watch", "a live view of a running training, from any machine"),
                       ("record", "append every metrics message of a running training to a CSV file, or write "
                                  "it for TensorBoard")):
        cmd = command(name, text)
        cmd.add_argument("run_id", metavar="RUN_ID|RUN_DIR", help="the run's id, or its directory (which names the "
                                                                   "id and, in endpoint.txt, the learner's endpoint)")
        cmd.add_argument("--connect", default="", help=f"an endpoint of the run (default: the run directory's "
                                                        f"endpoint.txt, else {DEFAULT_LISTEN})")
        cmd.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")
        cmd.add_argument("--zenoh-config", default="", help="a Zenoh JSON5 config file to start from")
        if name == "watch":
            cmd.add_argument("--json", action="store_true", help="one JSON object per metrics message")
        else:
            cmd.add_argument("--out", default="", metavar="FILE.csv", help="appended to; pandas reads it")
            cmd.add_argument("--tensorboard", default="", metavar="DIR",
                             help="write every value as a TensorBoard scalar against env steps, with the run's "
                                  "config, into DIR/<the run directory's name, or the run id>, as zenrl train "
                                  "--tensorboard does (needs pip install 'zenrl[tensorboard]')")

    plot_cmd = command("plot", "the figures of a run: curves, value/Q/policy maps, visited states")
    plot_cmd.add_argument("run_dir", metavar="RUN_DIR")
    plot_cmd.add_argument("--out", default="", help="where the PNGs go (default RUN_DIR/figures)")
    plot_cmd.add_argument("--window", type=int, default=100, help="episodes in the learning curve's rolling mean")
    plot_cmd.add_argument("--v1", type=float, default=0.0, help="dtheta1 of the maps' slice (rad/s)")
    plot_cmd.add_argument("--v2", type=float, default=0.0, help="dtheta2 of the maps' slice (rad/s)")
    plot_cmd.add_argument("--velocity-grid", action="store_true", help="also draw the maps at a grid of "
                                                                        "velocity pairs (the headless explorer)")
    explore_cmd = command("explore", "a window with velocity sliders over the maps")
    explore_cmd.add_argument("run_dir", metavar="RUN_DIR")
    render_cmd = command("render", "animate greedy episodes of a saved policy as a GIF (or an MP4, with ffmpeg)")
    render_cmd.add_argument("path", metavar="RUN_DIR|CHECKPOINT")
    render_cmd.add_argument("--out", default="episode.gif", help="the animation: .gif, or .mp4 where ffmpeg is "
                                                                  "installed")
    render_cmd.add_argument("--episodes", type=int, default=1, help="greedy episodes, one after the other")
    render_cmd.add_argument("--seed", type=int, default=0, help="which evaluation episodes")
    render_cmd.add_argument("--max-steps", type=int, default=500, help="an episode is cut after this many steps")

    for name, text in (("compare", "train several algorithms on several seeds; a table and overlaid curves"),
                       ("sweep", "train one algorithm over a grid of settings; a table and overlaid curves")):
        cmd = command(name, text, description=f"{text[0].upper()}{text[1:]}. Unlike zenrl train, runs default to "
                      "--mode inprocess and --stop-when-solved, so that a grid finishes quickly; "
                      "--mode processes and --no-stop-when-solved give train's behaviour.")
        if name == "compare":
            cmd.add_argument("--algos", default="dqn,reinforce,ac,ppo", help="comma-separated")
        else:
            cmd.add_argument("--algo", required=True, choices=tuple(ALGORITHMS), help="the algorithm to sweep")
            cmd.add_argument("--set", action="append", required=True, metavar="NAME=V1,V2,...",
                             help="a setting and its values (repeat for a grid); hidden takes 64,64/128,128")
        cmd.add_argument("--seeds", type=int, default=3, help="seeds 0..K-1 of every setting")
        cmd.add_argument("--out", default="", help=f"the report directory (default reports/{name}-<time>); "
                                                    "rerun with the same --out to finish a stopped grid")
        cmd.add_argument("--mode", default="inprocess", choices=("inprocess", "processes"),
                         help="how every run trains (train's default is processes)")
        cmd.add_argument("--steps", type=int, default=None, help="env-step budget of every run (default: each "
                                                                  "algorithm's)")
        cmd.add_argument("--stop-when-solved", action=argparse.BooleanOptionalAction, default=True,
                         help="stop each run when it first solves (train's default is to train the whole budget)")
        cmd.add_argument("--jobs", type=int, default=None, help="runs at once (default: as many as the cores "
                                                                 "hold without oversubscribing)")

    router_cmd = command("router", "run a Zenoh router that learners, actors and watchers connect to")
    router_cmd.add_argument("--listen", default=DEFAULT_LISTEN, help="the router's endpoint")
    router_cmd.add_argument("--zenoh-config", default="", help="a Zenoh JSON5 config file to start from")
    router_cmd.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")
    return parser


def train_command(args: argparse.Namespace, argv: list[str]) -> None:
    from zenrl.actors.envs import register_passed_envs

    from .train import train
    register_passed_envs()  # a grid's run: an env id its caller registered in its own process
    if args.resume:
        from .resume import check_resume_settings, display_settings, resume_config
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
    from .roles import standalone_learner
    cfg = config_from_args(args, get_algorithm(args.algo).config)
    with quiet_output(args.quiet):
        summary = standalone_learner(cfg, args.listen, args.connect)
    if not args.quiet:
        print_result(summary)
    if summary["stopped_by"] in STOP_SIGNAL_NAMES:  # exit 130, as zenrl train does when a signal stops it
        raise KeyboardInterrupt(summary["stopped_by"])


def actor_command(args: argparse.Namespace, _argv: list[str]) -> None:
    from .roles import standalone_actor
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
    from .watch import watch, watch_target
    run_id, connect = watch_target(args.run_id, args.connect)
    watch(connect, run_id, args.json, args.duration, args.zenoh_config or None)


def record_command(args: argparse.Namespace, _argv: list[str]) -> None:
    from .watch import record, tensorboard_target, watch_target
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
    from .roles import run_router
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
        from .rundir import check_endpoint, check_zenoh_config
        check_zenoh_config(getattr(args, "zenoh_config", "") or "")  # before any session or process starts
        for flag in ("listen", "connect"):
            check_endpoint(f"--{flag}", getattr(args, flag, "") or "")
        args.func(args, argv)
    except (ConfigError, ValueError, TrainingError, Unreachable) as exc:
        if not already_said(exc):
            print(f"zenrl: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
