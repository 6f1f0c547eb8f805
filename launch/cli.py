"""``zenrl``: train, or run the learner and actor roles separately on several machines."""
from __future__ import annotations

import argparse
import sys
import time

from algos import ALGORITHMS, ConfigError, get_algorithm
from protocol import ProtocolError, check_run_id, decode_run_config, keys_for
from protocol.session import DEFAULT_LISTEN, latest_subscriber, open_session

from .options import add_config_flags, algo_from_argv, config_from_args, config_from_dict
from .train import TrainingError, actor_main, learner_main, prepare, print_summary, train

ROLE_FLAGS = ("mode", "listen")  # decided by the subcommand, not by flags


def build_parser(argv: list[str]) -> argparse.ArgumentParser:
    algo = algo_from_argv(argv)
    config_cls = ALGORITHMS[algo].config if algo in ALGORITHMS else ALGORITHMS["ppo"].config
    parser = argparse.ArgumentParser(prog="zenrl", description="Distributed actor-learner deep RL over Eclipse Zenoh. "
                                     "Algorithms: " + "; ".join(a.summary for a in ALGORITHMS.values()))
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    train_cmd = commands.add_parser("train", help="train (learner and actors) and print the result",
                                    formatter_class=argparse.ArgumentDefaultsHelpFormatter,
                                    description=f"Flags and defaults shown are those of --algo {config_cls().algo}.")
    add_config_flags(train_cmd, config_cls, skip=("listen",))
    train_cmd.add_argument("--listen", default="", help=f"learner endpoint in processes mode (default "
                                                         f"{DEFAULT_LISTEN}, or a free port if that is taken)")

    learner_cmd = commands.add_parser("learner", help="run only the learner, for actors on other machines")
    add_config_flags(learner_cmd, config_cls, skip=ROLE_FLAGS)
    learner_cmd.add_argument("--listen", default=DEFAULT_LISTEN, help="endpoint actors connect to")

    actor_cmd = commands.add_parser("actor", help="run one actor against a learner; it takes the run's config "
                                                  "from the learner")
    actor_cmd.add_argument("--connect", default=DEFAULT_LISTEN, help="the learner's endpoint")
    actor_cmd.add_argument("--run-id", required=True, help="the run to join")
    actor_cmd.add_argument("--actor-id", type=int, default=0, help="unique per actor in the run")
    actor_cmd.add_argument("--zenoh-config", default="", help="a Zenoh JSON5 config file to start from")
    actor_cmd.add_argument("--wait", type=float, default=0.0, help="give up after this many seconds without "
                                                                   "hearing the learner (0: wait forever)")
    return parser


def fetch_run_config(connect: str, run_id: str, zenoh_config: str, wait_s: float) -> dict:
    """The learner re-publishes its config every second; an actor waits for it."""
    deadline = time.monotonic() + wait_s if wait_s else None
    with open_session(connect=[connect], config_file=zenoh_config or None) as session:
        sub = latest_subscriber(session, keys_for(run_id).config)
        print(f"zenrl actor: waiting for run {run_id} on {connect} ...", file=sys.stderr, flush=True)
        while deadline is None or time.monotonic() < deadline:
            sample = sub.try_recv()
            if sample is not None:
                try:
                    return decode_run_config(sample.payload.to_bytes(), run_id).config
                except ProtocolError as exc:
                    print(f"zenrl actor: ignoring a bad config message ({exc})", file=sys.stderr)
            time.sleep(0.05)
    raise TrainingError(f"no learner for run {run_id} answered on {connect} within {wait_s} s")


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    try:
        if args.command == "train":
            config_cls = get_algorithm(args.algo).config
            summary = train(config_from_args(args, config_cls))
            if summary["mode"] == "inprocess":
                print_summary(summary)
        elif args.command == "learner":
            cfg = config_from_args(args, get_algorithm(args.algo).config)
            cfg.mode = "processes"
            if not cfg.run_id:
                raise ConfigError("--run-id is required for a standalone learner, so actors can find it")
            cfg = prepare(cfg)
            print(f"zenrl learner: run {cfg.run_id} on {args.listen}; start actors with "
                  f"zenrl actor --connect {args.listen} --run-id {cfg.run_id}", flush=True)
            learner_main(cfg.to_dict(), args.listen)
        elif args.command == "actor":
            check_run_id(args.run_id)
            config = fetch_run_config(args.connect, args.run_id, args.zenoh_config, args.wait)
            config_from_dict(config).validate()
            actor_main(config, args.connect, args.actor_id)
    except (ConfigError, ValueError, TrainingError) as exc:
        print(f"zenrl: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("zenrl: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
