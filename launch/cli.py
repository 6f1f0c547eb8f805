"""``zenrl``: train, or run the learner and actor roles separately on several machines."""
from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from pathlib import Path


from zenrl import __version__
from zenrl.actors.envs import env_info
from zenrl.actors.evaluate import evaluate_greedy
from zenrl.algos import ALGORITHMS, ConfigError, get_algorithm
from zenrl.learner.run_files import read_json
from zenrl.protocol import ProtocolError, check_run_id, decode_run_config, keys_for
from zenrl.protocol.codec import MAX_ACTORS
from zenrl.protocol.session import DEFAULT_LISTEN, Unreachable, latest_subscriber, open_client, open_hub

from .options import HelpFormatter, add_config_flags, settings_defaults, algo_from_argv, config_from_args, config_from_dict, unknown_setting_message
from .train import (TrainingError, actor_main, check_endpoint, check_zenoh_config, learner_main, prepare, print_summary, resume_config,
                    train)
from .watch import record, watch

ROLE_FLAGS = ("mode", "listen")  # decided by the subcommand, not by flags


def settings_file(argv: list[str]) -> dict:
    """The settings of ``--config FILE`` (a JSON object of settings, or a run's config.json), read before
    the parser exists because they are its defaults. A run's own identity (run_dir, run_id, listen)
    is left out: the settings start a new run."""
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--config", default="")
    known, _ = pre.parse_known_args(argv)
    if not known.config:
        return {}
    values = read_json(Path(known.config))
    return {k: v for k, v in values.items() if k not in ("run_dir", "run_id", "listen")}


def build_parser(argv: list[str], file_settings: dict | None = None) -> argparse.ArgumentParser:
    file_settings = file_settings or {}
    algo = algo_from_argv(argv, default=str(file_settings.get("algo", "ppo")))
    config_cls = ALGORITHMS[algo].config if algo in ALGORITHMS else ALGORITHMS["ppo"].config
    defaults = settings_defaults(config_cls, file_settings)
    parser = argparse.ArgumentParser(prog="zenrl", description="Distributed actor-learner deep RL over Eclipse Zenoh. "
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
                           help="replace the run in --run-dir if there is one (without it, such a directory is refused)")
    train_cmd.add_argument("--resume", default="", metavar="RUN_DIR",
                           help="continue the run in RUN_DIR from its checkpoint, with its own config.json; "
                                "--steps N (above the steps it has done) extends its budget")

    learner_cmd = command("learner", "run only the learner, for actors on other machines")
    add_config_flags(learner_cmd, config_cls, skip=ROLE_FLAGS, defaults=defaults)
    learner_cmd.add_argument("--config", default="", metavar="FILE.json", help="take settings from a JSON file")
    learner_cmd.add_argument("--listen", default=DEFAULT_LISTEN, help="endpoint actors connect to")
    learner_cmd.add_argument("--connect", default="", help="also connect to this endpoint (a zenrl router that "
                                                           "actors and watchers use)")

    actor_cmd = command("actor", "run one actor against a learner; it takes the run's config from the learner")
    actor_cmd.add_argument("--connect", default=DEFAULT_LISTEN, help="the learner's endpoint")
    actor_cmd.add_argument("--run-id", required=True, help="the run to join")
    actor_cmd.add_argument("--actor-id", type=int, default=0, help="unique per actor in the run")
    actor_cmd.add_argument("--zenoh-config", default="", help="a Zenoh JSON5 config file to start from")
    actor_cmd.add_argument("--wait", type=float, default=0.0, help="give up after this many seconds without "
                                                                   "hearing the learner (0: wait forever)")
    eval_cmd = command("eval", "evaluate a saved policy greedily")
    eval_cmd.add_argument("path", metavar="RUN_DIR|CHECKPOINT")
    eval_cmd.add_argument("--episodes", type=int, default=100, help="greedy episodes, each in its own env")
    eval_cmd.add_argument("--env-id", default="", help="evaluate on another env with the same spaces "
                                                       "(default: the run's)")
    eval_cmd.add_argument("--seed", type=int, default=None, help="evaluation seed (default: the run's)")
    eval_cmd.add_argument("--json", action="store_true", help="print the result as JSON")

    for name, text in (("watch", "a live view of a running training, from any machine"),
                       ("record", "append every metrics message of a running training to a CSV file")):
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
            cmd.add_argument("--out", required=True, metavar="FILE.csv", help="appended to; pandas reads it")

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


def watch_target(run: str, connect: str) -> tuple[str, str]:
    """(run id, endpoint) of ``run``: a run id, or a run directory whose config.json names the id and
    whose endpoint.txt names the learner's endpoint (which may not be the default port)."""
    path = Path(run)
    if path.is_dir():
        if (path / "summary.json").exists():
            raise TrainingError(f"{path}: the run has finished (summary.json); its record is metrics.csv, and "
                                f"zenrl plot {path} draws it")
        config = read_json(path / "config.json")
        endpoint = path / "endpoint.txt"
        written = endpoint.read_text().strip() if endpoint.exists() else ""
        if not written and not connect:
            raise TrainingError(f"{path}: no endpoint.txt (an in-process run has no endpoint to watch); "
                                "give --connect")
        check_endpoint(f"{endpoint}:", written)
        return check_run_id(str(config.get("run_id", ""))), connect or written
    return check_run_id(run), connect or DEFAULT_LISTEN


ACTOR_RETRY_S = 10.0  # an actor waiting for its learner says so this often


def fetch_run_config(connect: str, run_id: str, zenoh_config: str, wait_s: float) -> dict:
    """The learner re-publishes its config every second; an actor waits for it, up to ``wait_s``
    (0: for ever), saying every ACTOR_RETRY_S seconds what it is waiting for."""
    deadline = time.monotonic() + wait_s if wait_s else None
    print(f"zenrl actor: waiting for run {run_id} on {connect} ...", file=sys.stderr, flush=True)
    while True:
        left = ACTOR_RETRY_S if deadline is None else min(ACTOR_RETRY_S, deadline - time.monotonic())
        if left <= 0:
            break
        try:
            with open_client([connect], config_file=zenoh_config or None, wait_s=left) as session:
                return wait_for_run_config(session, run_id, connect, deadline)
        except Unreachable as exc:
            if deadline is not None and time.monotonic() >= deadline:
                raise TrainingError(str(exc)) from None
            print(f"zenrl actor: still waiting: {exc}", file=sys.stderr, flush=True)
    raise TrainingError(f"no learner for run {run_id} answered on {connect} within {wait_s:g} s")


def wait_for_run_config(session, run_id: str, connect: str, deadline: float | None) -> dict:
    sub = latest_subscriber(session, keys_for(run_id).config)
    said_at, refused = time.monotonic(), set()
    while deadline is None or time.monotonic() < deadline:
        sample = sub.try_recv()
        if sample is not None:
            try:
                return decode_run_config(sample.payload.to_bytes(), run_id).config
            except ProtocolError as exc:
                if exc.reason not in refused:  # once per reason: a stranger cannot flood the terminal
                    refused.add(exc.reason)
                    print(f"zenrl actor: ignoring a bad config message ({exc}); further ones of this kind "
                          "are ignored quietly", file=sys.stderr)
        if time.monotonic() - said_at > ACTOR_RETRY_S:
            print(f"zenrl actor: connected to {connect}, but no learner publishes run {run_id} there yet",
                  file=sys.stderr, flush=True)
            said_at = time.monotonic()
        time.sleep(0.05)
    raise TrainingError(f"no learner for run {run_id} answered on {connect}")


def evaluate_saved(path: str, episodes: int, env_id: str = "", seed: int | None = None) -> dict:
    """Greedy returns of the policy in a run directory's checkpoint (or a checkpoint file)."""
    from zenrl.api import load
    if episodes < 1:
        raise ConfigError(f"--episodes must be > 0, got {episodes}")
    try:
        agent = load(path)
    except FileNotFoundError as exc:
        raise TrainingError(str(exc)) from None
    cfg = agent.cfg
    env_id = env_id or cfg.env_id
    target = env_info(env_id)
    if (agent.obs_dim, agent.num_actions) != (target.obs_dim, target.num_actions):
        raise ConfigError(f"--env-id {env_id} has other spaces than {cfg.env_id}, which the policy was trained on")
    returns = evaluate_greedy(agent.policy, env_id, episodes, cfg.seed if seed is None else seed)
    return {"algo": cfg.algo, "env_id": env_id, "episodes": episodes, "env_steps": agent.env_steps,
            "mean": float(returns.mean()), "std": float(returns.std()), "min": float(returns.min()),
            "max": float(returns.max())}


def run_figures(args: argparse.Namespace) -> None:
    import os

    import matplotlib
    headless = not os.environ.get("DISPLAY") and sys.platform.startswith("linux")
    if args.command == "explore" and headless:
        raise TrainingError("zenrl explore needs a display; headless, use zenrl plot --velocity-grid")
    if args.command != "explore":
        matplotlib.use("Agg")  # these write files; only the command line chooses a backend, never zenrl itself
    from zenrl.api import Run, load

    from . import figures  # matplotlib loads only for the commands that draw
    try:
        if args.command == "render":
            if args.episodes < 1:
                raise ConfigError(f"--episodes must be > 0, got {args.episodes}")
            figures.animation_writer(Path(args.out), fps=15)  # an MP4 without ffmpeg is refused before any work
            result = figures.render_episodes(load(args.path), Path(args.out), args.episodes, args.seed)
            print(f"zenrl render: {result['frames']} frames of {args.episodes} greedy episode(s) (returns "
                  f"{', '.join(f'{r:.0f}' for r in result['returns'])}) -> {args.out}")
            return
        if args.command == "plot" and args.window < 1:
            raise ConfigError(f"--window must be at least 1 episode, got {args.window}")
        run = Run(args.run_dir)
        if args.command == "explore":
            figures.explore(run.agent())
            return
        out = Path(args.out) if args.out else Path(args.run_dir) / "figures"
        for path in figures.plot_run(run, out, args.window, args.v1, args.v2, args.velocity_grid):
            print(path)
    except OSError as exc:  # a missing run, an --out that is a file, a folder that cannot be made
        raise TrainingError(f"{exc.filename or ''}: {exc.strerror}" if exc.strerror else str(exc)) from None


def run_experiments(args: argparse.Namespace) -> None:
    from .experiments import compare_settings, run_grid, sweep_settings, write_report
    if args.seeds < 1:
        raise ConfigError(f"--seeds must be > 0, got {args.seeds}")
    settings = (compare_settings([a.strip() for a in args.algos.split(",") if a.strip()])
                if args.command == "compare" else sweep_settings(args.algo, args.set))
    out = Path(args.out or f"reports/{args.command}-{time.strftime('%Y%m%d-%H%M%S')}")
    out.mkdir(parents=True, exist_ok=True)
    common = {"mode": args.mode, "stop_when_solved": args.stop_when_solved}
    if args.steps is not None:
        common["steps"] = args.steps
    runs = run_grid(settings, args.seeds, out, jobs=args.jobs, **common)
    table = write_report(settings, runs, out)
    print(table.to_string(index=False, float_format=lambda x: f"{x:,.1f}"))
    print(f"zenrl {args.command}: report in {out} (table.md, table.csv, runs.csv, curves_*.png)")


def run_router(listen: str, zenoh_config: str | None, duration_s: float | None) -> None:
    """A Zenoh router until Ctrl-C, SIGTERM or ``duration_s``."""
    stopping = []
    signal.signal(signal.SIGTERM, lambda *_: stopping.append(True))
    deadline = None if duration_s is None else time.monotonic() + duration_s
    with open_hub([listen], config_file=zenoh_config):
        print(f"zenrl router: listening on {listen}; connect learners, actors and watchers to it", flush=True)
        while not stopping and (deadline is None or time.monotonic() < deadline):
            time.sleep(0.1)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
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
        if getattr(args, "zenoh_config", ""):
            check_zenoh_config(args.zenoh_config)  # before any session or process starts
        for flag in ("listen", "connect"):
            check_endpoint(f"--{flag}", getattr(args, flag, "") or "")
        if args.command == "actor" and not 0 <= args.actor_id < MAX_ACTORS:
            raise ConfigError(f"--actor-id must be in [0, {MAX_ACTORS}), got {args.actor_id}")
        if args.command == "train":
            if args.resume:
                given = [t.split("=")[0] for t in argv[1:] if t.startswith("--")]
                others = [t for t in given if t not in ("--resume", "--steps")]
                if others:
                    raise ConfigError(f"--resume continues a run with its own config (only --steps may extend its "
                                      f"budget); drop {' '.join(others)}")
                cfg, resume = resume_config(args.resume, args.steps if "--steps" in given else None), True
            else:
                cfg, resume = config_from_args(args, get_algorithm(args.algo).config), False
            summary = train(cfg, resume=resume, overwrite=args.overwrite)
            if summary["mode"] == "inprocess":
                print_summary(summary)
        elif args.command == "eval":
            result = evaluate_saved(args.path, args.episodes, args.env_id, args.seed)
            print(json.dumps(result, sort_keys=True) if args.json else
                  f"[{result['algo']}] {result['env_id']}: greedy return {result['mean']:.1f} +/- {result['std']:.1f} "
                  f"(min {result['min']:.0f}, max {result['max']:.0f}) over {result['episodes']} episodes, "
                  f"policy at {result['env_steps']:,} env steps")
        elif args.command == "watch":
            run_id, connect = watch_target(args.run_id, args.connect)
            watch(connect, run_id, args.json, args.duration, args.zenoh_config or None)
        elif args.command == "record":
            run_id, connect = watch_target(args.run_id, args.connect)
            rows = record(connect, run_id, Path(args.out), args.duration, args.zenoh_config or None)
            print(f"zenrl record: {rows} rows appended to {args.out}", file=sys.stderr)
        elif args.command in ("plot", "explore", "render"):
            run_figures(args)
        elif args.command in ("compare", "sweep"):
            run_experiments(args)
        elif args.command == "router":
            run_router(args.listen, args.zenoh_config or None, args.duration)
        elif args.command == "learner":
            cfg = config_from_args(args, get_algorithm(args.algo).config)
            cfg.mode = "processes"
            if not cfg.run_id:
                raise ConfigError("--run-id is required for a standalone learner, so actors can find it")
            cfg = prepare(cfg)
            (Path(cfg.run_dir) / "endpoint.txt").write_text(args.listen + "\n")  # for zenrl watch RUN_DIR
            # Through a router, actors on other hosts reach the learner by the router, not by its own listener
            reach = args.connect or args.listen
            print(f"zenrl learner: run {cfg.run_id} on {args.listen}{f' via {args.connect}' if args.connect else ''}; "
                  f"start actors with zenrl actor --connect {reach} --run-id {cfg.run_id}", flush=True)
            learner_main(cfg.to_dict(), args.listen, args.connect)
        elif args.command == "actor":
            check_run_id(args.run_id)
            config = fetch_run_config(args.connect, args.run_id, args.zenoh_config, args.wait)
            config_from_dict(config).validate()
            actor_main(config, args.connect, args.actor_id, zenoh_config=args.zenoh_config)
    except (ConfigError, ValueError, TrainingError, Unreachable) as exc:
        print(f"zenrl: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("zenrl: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
