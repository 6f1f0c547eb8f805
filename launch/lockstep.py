"""``--mode inprocess``: every role in this process, on one Zenoh session (no socket), in lockstep.
An actor catches up with the learner's newest weights and credit, publishes a chunk, and the learner
handles that chunk before anything else happens, and waits for the actors however long a loaded
machine keeps them from stepping (no wall-clock stall: ``LearnerLoop``'s ``lockstep_actors``), so a seeded
run is reproducible.
"""
from __future__ import annotations

import time
from pathlib import Path

import torch

from zenrl.actors.actor import Actor
from zenrl.algos import TrainConfig, get_algorithm
from zenrl.learner.learner import LearnerLoop
from zenrl.protocol.session import open_session

from .errors import TrainingError
from .signals import StopRequested
from .sinks import MetricsFeed
from .spawn import release_early

IDLE_GIVE_UP_S = 10.0
LOCKSTEP_TIMEOUT_S = 30.0  # one in-session Zenoh delivery takes well under a millisecond


def run_inprocess(cfg: TrainConfig, resume: bool = False, feed: MetricsFeed | None = None) -> dict:
    """Every role in this process. Ctrl-C or SIGTERM stops it as it stops a processes-mode run: the
    checkpoint and summary are written, then KeyboardInterrupt is raised. ``feed`` subscribes on the
    run's session, and its sinks get the records between the lockstep's rounds; a sink's stop request
    takes the signal's path, without the KeyboardInterrupt."""
    feed = feed or MetricsFeed()
    release_early()
    algorithm = get_algorithm(cfg.algo)
    torch.set_num_threads(cfg.torch_threads)
    if cfg.progress_every:
        print(f"zenrl: run {cfg.run_id} in-process, {cfg.actors} actor loop(s), run dir {cfg.run_dir}", flush=True)
    stop = StopRequested()
    try:
        with open_session(config_file=cfg.zenoh_config or None) as session:
            feed.attach(session, cfg.run_id)  # before any role publishes
            feed.expect_learner()  # the learner is this process
            actors = [Actor(cfg, algorithm, session, i, cfg.actors) for i in range(cfg.actors)]
            learner = LearnerLoop(cfg, algorithm, session, Path(cfg.run_dir), resume=resume,
                                  interrupted=lambda: bool(stop), lockstep_actors=[a.actor_id for a in actors])
            run_lockstep(learner, actors, stop, feed)
            summary = learner.finish("inprocess", cfg.actors, stopped_by=stop.signal)
            feed.close(summary)
    finally:
        feed.close()
        stop.restore()
    feed.raise_for_stop(stop, summary)
    return summary


def poll_until_handled(learner: LearnerLoop, actor_id: int, seq: int, timeout_s: float) -> None:
    """Poll ``learner`` until chunk ``seq`` of ``actor_id`` has been handled."""
    deadline = learner.clock() + timeout_s
    while learner.credit.received.get(actor_id, -1) < seq and not learner.done():  # once done, poll takes no more
        if learner.clock() > deadline:
            raise TimeoutError(f"chunk {seq} of actor {actor_id} was not handled within {timeout_s:.0f} s "
                               f"(rejected so far: {learner.rejections() or 'none'})")
        learner.poll(max_wait_s=0.001, max_chunks=1)


def run_lockstep(learner: LearnerLoop, actors: list[Actor], stop: StopRequested,
                 feed: MetricsFeed | None = None) -> None:
    feed = feed or MetricsFeed()
    idle_since = None
    while not learner.done() and not stop:
        acted = False
        for actor in actors:
            if learner.done():
                break
            # Zenoh delivers on its own threads even within one session: waiting for each
            # message to arrive is what makes the run independent of thread timing.
            actor.catch_up(learner.version, learner.credit.consumed.get(actor.actor_id, -1), LOCKSTEP_TIMEOUT_S)
            if actor.has_credit():
                chunk = actor.run_chunk()
                poll_until_handled(learner, actor.actor_id, chunk.seq, LOCKSTEP_TIMEOUT_S)
                acted = True
        feed.poll(stop)  # a sink's stop request ends the loop as a signal does
        if acted:
            idle_since = None
            continue
        # No actor has credit, so the learner is holding every chunk: only its partial-batch
        # update (every actor at its window) can go on; a long silence is a bug.
        learner.poll(max_wait_s=0.005)
        idle_since = idle_since or time.monotonic()
        if time.monotonic() - idle_since > IDLE_GIVE_UP_S:
            raise TrainingError(f"in-process actors have had no credit for {IDLE_GIVE_UP_S:.0f} s and the "
                                "learner has nothing to do")
