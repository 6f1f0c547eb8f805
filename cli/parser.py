"""The ``zenrl`` command's parser: every subcommand and its flags, a flag for every setting of the
algorithm's config dataclass (its type, default, help and choices from the field), read without
torch, gymnasium, pandas or matplotlib, so ``zenrl --help`` and a command's ``--help`` answer at once.

A flag's text is converted and checked by the code ``zenrl.train`` uses for a Python value
(``zenrl.launch.options.convert``).
"""
from __future__ import annotations

import argparse
import dataclasses
import difflib
import re
import typing
from pathlib import Path

from zenrl import __version__
from zenrl.algos import ALGORITHMS, ConfigError, TrainConfig
from zenrl.algos.fields import aliases_of, flag_name
from zenrl.launch.options import convert, converted_settings, fits_here
from zenrl.launch.seeds import SEEDS_HELP, parse_seeds
from zenrl.protocol.session import DEFAULT_LISTEN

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
        return commands.add_parser(name, help=help, formatter_class=HelpFormatter, **kwargs)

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
        cmd.add_argument("--seeds", type=parse_seeds, default="3", help=f"the seeds of every setting: {SEEDS_HELP}")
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


def _flag_type(kind: type):
    def parse(text: str):
        try:
            return convert(kind, text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    parse.__name__ = kind.__name__
    return parse


class OneLineParser(argparse.ArgumentParser):
    """Refuses a command line in one line, as every other error of the command is, with the closest
    choice when a value is not one of them (``--algo ppo2``: ``ppo``), instead of the usage first."""

    def error(self, message: str):
        wrong = re.search(r"invalid choice: '?([^' ]*)'? \(choose from (.*)\)", message)
        if wrong:
            choices = [c.strip(" '") for c in wrong.group(2).split(",")]
            close = difflib.get_close_matches(wrong.group(1), choices, n=1, cutoff=0.5)
            message += f"; did you mean {close[0]}?" if close else ""
        self.exit(2, f"{self.prog}: error: {message} ({self.prog} --help shows the usage)\n")


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows a flag's default unless its help says it already, or there is none worth showing."""

    def _get_help_string(self, action) -> str:
        text = action.help or ""
        nothing = action.default is None or action.default is False or action.default == "" or \
            action.default is argparse.SUPPRESS  # identity: 0 and 0.0 are defaults worth showing
        if "(default" in text or nothing or not action.option_strings:
            return text
        return text + " (default: %(default)s)"


def add_config_flags(parser: argparse.ArgumentParser, config_cls: type[TrainConfig],
                     skip: tuple[str, ...] = (), defaults: dict | None = None) -> None:
    """A flag for every field of ``config_cls``; ``defaults`` (from --config FILE) override the class's."""
    defaults = defaults or {}
    hints = typing.get_type_hints(config_cls)
    for f in dataclasses.fields(config_cls):
        if f.name in skip:
            continue
        kind = hints[f.name]
        help_text = f.metadata.get("help", "")
        flags = [flag_name(name) for name in (f.name, *f.metadata.get("aliases", ()))]
        default = defaults.get(f.name, f.default)
        if kind is bool:
            parser.add_argument(*flags, dest=f.name, default=default, action=argparse.BooleanOptionalAction,
                                help=help_text)
            continue
        choices = f.metadata.get("choices")
        if f.name == "algo":
            choices = tuple(ALGORITHMS)
        parser.add_argument(*flags, dest=f.name, type=_flag_type(kind), default=default, choices=choices,
                            metavar=None if choices else f.name.upper(), help=help_text)


def algo_from_argv(argv: list[str], default: str = "ppo") -> str:
    """The --algo value, read before the full parser exists, because it decides the other defaults."""
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--algo", default=default)
    known, _ = pre.parse_known_args(argv)
    return known.algo


def config_from_args(args: argparse.Namespace, config_cls: type[TrainConfig]) -> TrainConfig:
    """The validated config the flags give (``fits_here``); ``zenrl learner``'s actors run elsewhere."""
    names = {f.name for f in dataclasses.fields(config_cls)}
    cfg = config_cls(**{k: v for k, v in vars(args).items() if k in names})
    return fits_here(cfg, actors_here=getattr(args, "command", "train") != "learner")


def settings_defaults(config_cls: type[TrainConfig], settings: dict) -> dict:
    """``settings`` from --config FILE, as flag defaults. A file of another algorithm's settings is refused
    as a whole, naming the keys that algorithm does not have: ``--algo`` beside a run's config.json
    cannot turn it into another algorithm's run."""
    algo, theirs = config_cls().algo, str(settings.get("algo", config_cls().algo))
    if theirs != algo:
        names = {f.name for f in dataclasses.fields(config_cls)} | set(aliases_of(config_cls))
        foreign = sorted(k.replace("-", "_") for k in settings if k.replace("-", "_") not in names)
        if foreign:
            shown = ", ".join(foreign[:6]) + (", ..." if len(foreign) > 6 else "")
            raise ConfigError(f"--config holds {theirs} settings, and --algo {algo} has no {shown}: drop --algo "
                              f"to train {theirs} again, or give --algo {algo} a settings file without those keys")
        settings = {k: v for k, v in settings.items() if k != "algo"}
    return converted_settings(config_cls, settings, source="--config: ")

