"""The roles of a run as they run in their own processes: ``learner_main`` (listens, learns, publishes
the run's config for actors elsewhere, then checkpoints, evaluates and writes the summary) and
``actor_main`` (connects and acts until the learner says Stop). A processes-mode run's children call
these (launch/child.py); ``zenrl learner``, ``zenrl actor`` and ``zenrl router`` start them by hand on
several machines, through ``standalone_learner``, ``standalone_actor`` (which first fetches the run's
config from its learner) and ``run_router``.

A learner's session, and its claim that it is its run's only learner, are launch/learner_hub.py's.
"""
from __future__ import annotations

import math
import signal
import sys
import time
from pathlib import Path

import torch

from zenrl.actors.actor import Actor
from zenrl.algos import ConfigError, TrainConfig, get_algorithm
from zenrl.algos.config import actor_limits
from zenrl.learner.learner import LearnerLoop
from zenrl.learner.run_files import RunFilesNotWritten, atomic_write_bytes, os_reason
from zenrl.protocol import ProtocolError, RunConfig, check_run_id, decode_run_config, encode_run_config, keys_for, spans
from zenrl.protocol.codec import MAX_ACTORS
from zenrl.protocol.metrics_limits import metrics_limits
from zenrl.protocol.session import Unreachable, latest_subscriber, open_client, open_hub, reliable_publisher

from .errors import TrainingError
from .learner_hub import claim_run_id, open_learner_hub
from .options import config_from_dict
from .rundir import check_config, claim_run_dir
from .runlock import RunLock
from .signals import StopRequested
from .sinks import MetricsFeed
from .tensorboard import require_tensorboard, tensorboard_sink


def learner_main(config: dict, listen: str, connect: str = "", resume: bool = False,
                 supervisor_pid: int | None = None, stop: StopRequested | None = None, may_move: bool = False,
                 lock: RunLock | None = None) -> dict:
    """A processes-mode run's learner process: listens on ``listen`` (``may_move``: an endpoint its
    supervisor chose, which it leaves for a free port if another process took it first), writes the
    endpoint it listens on to endpoint.txt, and learns until the run ends (``run_learner``). One that
    cannot listen says why in one line and exits with code 2. ``lock``: the run directory's, shared by
    its supervisor (handover.py)."""
    cfg = config_from_dict(config)
    torch.set_num_threads(cfg.torch_threads)
    stop = stop if stop is not None else StopRequested(supervisor_pid)
    try:
        with spans.span("session open"):
            session, listen = open_learner_hub(listen, connect, cfg.zenoh_config, may_move)
    except TrainingError as exc:
        if supervisor_pid is None:
            raise
        print(f"zenrl learner: error: {exc}", file=sys.stderr, flush=True)
        sys.exit(2)
    with session:
        if connect:
            token = claim_run_id(session, cfg.run_id, connect)  # noqa: F841  (held for the run)
        return run_learner(session, cfg, listen, resume, stop, lock=lock, supervised=supervisor_pid is not None)


def run_learner(session, cfg: TrainConfig, listen: str, resume: bool, stop: StopRequested,
                feed: MetricsFeed | None = None, lock: RunLock | None = None, supervised: bool = False) -> dict:
    """Learn on ``session`` until the budget, the solve or a stop request, then checkpoint, evaluate
    and write the summary. A stop (a signal, or the supervisor gone) ends the update in progress at its
    next gradient step. ``lock``: the run directory's, shared with the supervisor (handover.py), so the
    directory stays locked while this process can write to it; a learner whose supervisor is gone names
    itself in .lock, writes its final save and removes .lock as it lets go. ``feed``: sinks of the
    run's metrics (a standalone learner's ``--tensorboard``), polled between the learner's polls.

    The learner sends Stop as it finishes (``LearnerLoop.finish``), and repeats it after the summary
    (``repeats_stop``) for actors that may be mid-reconnect, which no one else stops."""
    feed = feed or MetricsFeed()
    feed.expect_learner()  # this process is the run's learner
    run_dir = Path(cfg.run_dir)
    if listen:  # for the supervisor, which tells the actors, and for zenrl watch RUN_DIR
        try:
            atomic_write_bytes(run_dir / "endpoint.txt", f"{listen}\n".encode())
        except OSError as exc:  # a full disk: nothing of the run is written yet, so nothing is lost
            raise RunFilesNotWritten(f"{run_dir}: could not write endpoint.txt ({os_reason(exc)}), so the run "
                                     "did not start") from None
    config_pub = reliable_publisher(session, keys_for(cfg.run_id).config)
    encoded_config = encode_run_config(RunConfig(cfg.run_id, public_config(cfg)))
    learner = LearnerLoop(cfg, get_algorithm(cfg.algo), session, run_dir, resume=resume,
                          interrupted=lambda: bool(stop))
    last_config = 0.0
    while not learner.done() and not stop:
        learner.poll(max_wait_s=0.05, stop=stop)
        feed.poll(stop)
        if time.monotonic() - last_config > 1.0:
            config_pub.put(encoded_config)
            last_config = time.monotonic()
    spans.moment("training done")
    if stop:
        print(f"zenrl learner: {stop.signal}: stopping at {learner.env_steps:,} env steps", file=sys.stderr,
              flush=True)
    orphan = stop.gone and lock is not None
    if orphan:
        lock.name_holder()  # its supervisor's pid names no one now
    try:
        summary = learner.finish(cfg.mode, cfg.actors, stopped_by=stop.signal)
    finally:
        if orphan:
            lock.release()
    for _ in range(3 if repeats_stop(supervised, cfg.actors, summary["actors_seen"]) else 0):  # Stop is tiny
        learner.stop_actors()
        time.sleep(0.05)
    return summary


def repeats_stop(supervised: bool, actors: int, actors_seen: dict[str, dict]) -> bool:
    """Whether the learner repeats its Stop after the summary, 50 ms apart, for an actor that missed the
    first one: one that hears none waits for its learner until it is stopped by hand. A supervised
    learner's actors are its supervisor's children, ids 0 .. ``actors`` - 1, which the supervisor stops
    through their standard input once this process has exited (or which stop by themselves, their
    supervisor gone), so it exits at once, unless an actor from elsewhere joined (an id of
    ``actors_seen`` above them)."""
    return not supervised or any(int(actor_id) >= actors for actor_id in actors_seen)


# The learner's own connection settings: paths and endpoints on its machine, which mean nothing (or
# something else) on an actor's. Every role connects with its own.
CONNECTION_SETTINGS = ("zenoh_config", "listen")


def public_config(cfg: TrainConfig) -> dict:
    """The config the learner publishes for actors on other machines: everything but its connection settings."""
    return {**cfg.to_dict(), **{name: "" for name in CONNECTION_SETTINGS}}


def actor_main(config: dict, connect: str, actor_id: int, supervisor_pid: int | None = None,
               stop: StopRequested | None = None, zenoh_config: str | None = None) -> None:
    """An actor process: connects to the learner and acts until it says Stop, or its supervisor asks it
    to stop or is gone.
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
    to the run directory for ``zenrl watch RUN_DIR``, until its run ends. It checks that its run id is
    not taken on the network it joins (``claim_run_id``) before it touches the run directory, which it
    holds locked until the run ends."""
    cfg.mode = "processes"
    if not cfg.run_id:
        raise ConfigError("--run-id is required for a standalone learner, so actors can find it")
    cfg = check_config(cfg)
    if cfg.tensorboard:
        require_tensorboard(cfg.tensorboard)  # before any run file is touched
    torch.set_num_threads(cfg.torch_threads)
    session, listen = open_learner_hub(listen, connect, cfg.zenoh_config, may_move=False)
    with session, RunLock() as lock:
        token = claim_run_id(session, cfg.run_id, connect) if connect else None  # noqa: F841  (held for the run)
        claim_run_dir(cfg, lock=lock)
        # Through a router, actors on other hosts reach the learner by the router, not by its own listener
        reach = connect or listen
        print(f"zenrl learner: run {cfg.run_id} on {listen}{f' via {connect}' if connect else ''}; "
              f"start actors with zenrl actor --connect {reach} --run-id {cfg.run_id}", flush=True)
        feed = MetricsFeed([tensorboard_sink(cfg)], limits=metrics_limits(cfg.to_dict()))
        feed.attach(session, cfg.run_id)
        try:
            summary = run_learner(session, cfg, listen, resume=False, stop=StopRequested(), feed=feed)
            feed.close(summary or None)
        finally:
            feed.close()
        if feed.error is not None:  # the TensorBoard writer could not close its file
            raise feed.error
        return summary


def standalone_actor(connect: str, run_id: str, actor_id: int, zenoh_config: str, wait_s: float) -> None:
    """``zenrl actor``: one actor of run ``run_id``, with the config its learner publishes, until Stop.
    ``wait_s``: give up after that long without the config (``--give-up-after``)."""
    if not 0 <= actor_id < MAX_ACTORS:
        raise ConfigError(f"--actor-id must be in [0, {MAX_ACTORS}), got {actor_id}")
    if not (math.isfinite(wait_s) and wait_s > 0):
        raise ConfigError(f"--give-up-after must be a number of seconds above 0, got {wait_s:g}: every wait has a "
                          "deadline (give a large one to wait long)")
    check_run_id(run_id)
    config = fetch_run_config(connect, run_id, zenoh_config, wait_s)
    config_from_dict(config).validate()
    actor_main(config, connect, actor_id, zenoh_config=zenoh_config)


ACTOR_RETRY_S = 10.0  # an actor waiting for its learner says so this often


def fetch_run_config(connect: str, run_id: str, zenoh_config: str, wait_s: float) -> dict:
    """The learner re-publishes its config every second; an actor waits for it, up to ``wait_s``,
    saying every ACTOR_RETRY_S seconds what it is waiting for. A learner that has ended publishes
    nothing, as one not started yet: the error at the deadline says that it may be either."""
    deadline = time.monotonic() + wait_s
    print(f"zenrl actor: waiting for run {run_id} on {connect} ...", file=sys.stderr, flush=True)
    while True:
        left = min(ACTOR_RETRY_S, deadline - time.monotonic())
        if left <= 0:
            break
        try:
            with open_client([connect], config_file=zenoh_config or None, wait_s=left) as session:
                return wait_for_run_config(session, run_id, connect, deadline, wait_s)
        except Unreachable as exc:
            if time.monotonic() >= deadline:
                raise TrainingError(str(exc)) from None
            print(f"zenrl actor: still waiting: {exc}", file=sys.stderr, flush=True)
    raise TrainingError(f"no learner for run {run_id} answered on {connect} within {wait_s:g} s")


def no_run_there(run_id: str, connect: str, wait_s: float) -> TrainingError:
    return TrainingError(f"connected to {connect}, but no learner published run {run_id} there within {wait_s:g} s: "
                         "it has not started, or it has ended (an actor that comes after its run cannot tell); "
                         "--give-up-after S waits longer")


def wait_for_run_config(session, run_id: str, connect: str, deadline: float, wait_s: float) -> dict:
    sub = latest_subscriber(session, keys_for(run_id).config)
    said_at, refused = time.monotonic(), set()
    while time.monotonic() < deadline:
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
            print(f"zenrl actor: connected to {connect}, but no learner publishes run {run_id} there yet "
                  f"(giving up in {deadline - time.monotonic():.0f} s)", file=sys.stderr, flush=True)
            said_at = time.monotonic()
        time.sleep(0.05)
    raise no_run_there(run_id, connect, wait_s)


def run_router(listen: str, zenoh_config: str | None, duration_s: float | None) -> None:
    """A Zenoh router until Ctrl-C, SIGTERM or ``duration_s``."""
    stopping = []
    signal.signal(signal.SIGTERM, lambda *_: stopping.append(True))
    deadline = None if duration_s is None else time.monotonic() + duration_s
    with open_hub([listen], config_file=zenoh_config):
        print(f"zenrl router: listening on {listen}; connect learners, actors and watchers to it", flush=True)
        while not stopping and (deadline is None or time.monotonic() < deadline):
            time.sleep(0.1)
