"""The roles of a run as they run in their own processes: ``learner_main`` (listens, learns, publishes
the run's config for actors elsewhere, then checkpoints, evaluates and writes the summary) and
``actor_main`` (connects and acts until the learner says Stop). A processes-mode run's children call
these (launch/child.py); ``zenrl learner``, ``zenrl actor`` and ``zenrl router`` start them by hand on
several machines, through ``standalone_learner``, ``standalone_actor`` (which first fetches the run's
config from its learner) and ``run_router``.
"""
from __future__ import annotations

import signal
import sys
import time
from pathlib import Path

import torch

from zenrl.actors.actor import Actor
from zenrl.algos import ConfigError, TrainConfig, get_algorithm
from zenrl.algos.config import actor_limits
from zenrl.learner.learner import LearnerLoop
from zenrl.protocol import ProtocolError, RunConfig, check_run_id, decode_run_config, encode_run_config, keys_for
from zenrl.protocol.codec import MAX_ACTORS
from zenrl.protocol.session import Unreachable, latest_subscriber, open_client, open_hub, reliable_publisher

from .errors import TrainingError
from .options import config_from_dict
from .rundir import prepare
from .signals import StopRequested


def learner_main(config: dict, listen: str, connect: str = "", resume: bool = False,
                 supervisor_pid: int | None = None, stop: StopRequested | None = None) -> dict:
    """A learner process: listens on ``listen``, learns until the budget, the solve or a stop request,
    then checkpoints, evaluates and writes the summary."""
    cfg = config_from_dict(config)
    torch.set_num_threads(cfg.torch_threads)
    algorithm = get_algorithm(cfg.algo)
    stop = stop if stop is not None else StopRequested(supervisor_pid)
    with open_hub(listen=[listen] if listen else [], connect=[connect] if connect else [],
                  config_file=cfg.zenoh_config or None) as session:
        config_pub = reliable_publisher(session, keys_for(cfg.run_id).config)
        encoded_config = encode_run_config(RunConfig(cfg.run_id, public_config(cfg)))
        learner = LearnerLoop(cfg, algorithm, session, Path(cfg.run_dir), resume=resume)
        last_config = 0.0
        while not learner.done() and not stop:
            learner.poll(max_wait_s=0.05)
            if time.monotonic() - last_config > 1.0:
                config_pub.put(encoded_config)
                last_config = time.monotonic()
        if stop:
            print(f"zenrl learner: {stop.signal}: stopping at {learner.env_steps:,} env steps", file=sys.stderr,
                  flush=True)
        summary = learner.finish(cfg.mode, cfg.actors, stopped_by=stop.signal)
        for _ in range(3):  # Stop is tiny; repeat it so an actor mid-reconnect still hears it
            learner.stop_actors()
            time.sleep(0.05)
    return summary


# The learner's own connection settings: paths and endpoints on its machine, which mean nothing (or
# something else) on an actor's. Every role connects with its own.
CONNECTION_SETTINGS = ("zenoh_config", "listen")


def public_config(cfg: TrainConfig) -> dict:
    """The config the learner publishes for actors on other machines: everything but its connection settings."""
    return {**cfg.to_dict(), **{name: "" for name in CONNECTION_SETTINGS}}


def actor_main(config: dict, connect: str, actor_id: int, supervisor_pid: int | None = None,
               stop: StopRequested | None = None, zenoh_config: str | None = None) -> None:
    """An actor process: connects to the learner and acts until it says Stop (or the supervisor is gone).
    ``zenoh_config``: the actor's own Zenoh config file (default: the run's, for an actor on the
    learner's machine)."""
    cfg = config_from_dict(config)
    torch.set_num_threads(1)
    stop = stop if stop is not None else StopRequested(supervisor_pid)
    zenoh_config = cfg.zenoh_config if zenoh_config is None else zenoh_config
    with open_client([connect], config_file=zenoh_config or None) as session:
        Actor(cfg, get_algorithm(cfg.algo), session, actor_id, cfg.actors).run(keep_going=lambda: not stop)


def standalone_learner(cfg: TrainConfig, listen: str, connect: str) -> dict:
    """``zenrl learner``: a processes-mode learner with a run id actors can be told, its endpoint written
    to the run directory for ``zenrl watch RUN_DIR``, until its run ends."""
    cfg.mode = "processes"
    if not cfg.run_id:
        raise ConfigError("--run-id is required for a standalone learner, so actors can find it")
    cfg = prepare(cfg)
    (Path(cfg.run_dir) / "endpoint.txt").write_text(listen + "\n")  # for zenrl watch RUN_DIR
    # Through a router, actors on other hosts reach the learner by the router, not by its own listener
    reach = connect or listen
    print(f"zenrl learner: run {cfg.run_id} on {listen}{f' via {connect}' if connect else ''}; "
          f"start actors with zenrl actor --connect {reach} --run-id {cfg.run_id}", flush=True)
    return learner_main(cfg.to_dict(), listen, connect)


def standalone_actor(connect: str, run_id: str, actor_id: int, zenoh_config: str, wait_s: float) -> None:
    """``zenrl actor``: one actor of run ``run_id``, with the config its learner publishes, until Stop."""
    if not 0 <= actor_id < MAX_ACTORS:
        raise ConfigError(f"--actor-id must be in [0, {MAX_ACTORS}), got {actor_id}")
    check_run_id(run_id)
    config = fetch_run_config(connect, run_id, zenoh_config, wait_s)
    config_from_dict(config).validate()
    actor_main(config, connect, actor_id, zenoh_config=zenoh_config)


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
                return decode_run_config(sample.payload.to_bytes(), run_id, actor_limits()).config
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


def run_router(listen: str, zenoh_config: str | None, duration_s: float | None) -> None:
    """A Zenoh router until Ctrl-C, SIGTERM or ``duration_s``."""
    stopping = []
    signal.signal(signal.SIGTERM, lambda *_: stopping.append(True))
    deadline = None if duration_s is None else time.monotonic() + duration_s
    with open_hub([listen], config_file=zenoh_config):
        print(f"zenrl router: listening on {listen}; connect learners, actors and watchers to it", flush=True)
        while not stopping and (deadline is None or time.monotonic() < deadline):
            time.sleep(0.1)
