"""``--mode processes``: the learner and each actor in a fresh interpreter of its own, over loopback TCP,
where nothing waits for anything but credit. ``run_processes`` chooses the learner's endpoint; the
``Supervisor`` starts the children, tells the actors the endpoint the learner reports it listens on
(which can differ: only binding a port claims it, and another run may bind it first), restarts actors
that die, relays a stop to the learner and makes sure no child outlives the run.
"""
from __future__ import annotations

import json
import os
import socket
import sys
import time
from pathlib import Path

from zenrl.algos import TrainConfig
from zenrl.learner.hints import resume_advice
from zenrl.learner.run_files import CHECKPOINT, RunFilesNotWritten, os_reason, write_json
from zenrl.protocol import spans
from zenrl.protocol.session import DEFAULT_LISTEN

from .actor_restarts import ActorRestarts
from .child_process import ChildProcess, signal_name
from .errors import FILES_NOT_WRITTEN, TrainingError
from .rundir import port_free
from .runlock import RunLock
from .signals import StopRequested
from .sinks import MetricsFeed


def choose_listen(requested: str) -> str:
    """The requested endpoint; by default 127.0.0.1:7447, or a free port when that one is taken. Only
    the learner's bind claims it: a chosen endpoint the learner finds taken, it leaves for another."""
    if requested:
        return requested
    host, port = "127.0.0.1", int(DEFAULT_LISTEN.rsplit(":", 1)[1])
    if not port_free(host, port):
        with socket.socket() as s:
            s.bind((host, 0))
            port = s.getsockname()[1]
        print(f"zenrl: {DEFAULT_LISTEN} is taken; the learner listens on tcp/{host}:{port}", file=sys.stderr)
    return f"tcp/{host}:{port}"


def run_processes(cfg: TrainConfig, resume: bool = False, feed: MetricsFeed | None = None,
                  lock: RunLock | None = None) -> dict:
    """``lock``: the run directory's, which this process holds and shares with the learner."""
    return Supervisor(cfg, choose_listen(cfg.listen), resume, may_move=not cfg.listen, feed=feed, lock=lock).run()


class Supervisor:
    """Runs the learner and the actors as child processes and keeps them going.

    The actors' interpreters import while the learner starts; each is given its role once the learner
    has written the endpoint it listens on to endpoint.txt, so an actor only ever connects to its own
    run's learner. This process holds the run directory's lock (train.py) and shares it with the learner
    (handover.py), which goes on holding it if this process is killed, until it has written its final
    checkpoint and summary and exits.

    An actor that dies is restarted (``actors``, actor_restarts.py). A learner that dies ends the run
    with a TrainingError that says how to resume. SIGTERM or Ctrl-C asks the learner to stop:
    it writes its checkpoint and summary and tells the actors to stop; stragglers are killed.
    Children watch this process and stop on their own if it disappears, even after a kill -9.

    Its ``feed`` (sinks.py) connects to the learner once it listens, as ``zenrl watch`` would, and passes
    the run's metrics to its sinks between the supervisor's checks; a sink's stop request is relayed to
    the learner as a signal is.
    """

    FEED_POLL_S = 0.005
    LISTEN_TIMEOUT_S = 120.0  # for the learner to listen: its interpreter imports torch first, slowly on a busy machine
    STOP_TIMEOUT_S = 60.0  # the learner's final checkpoint, summary and evaluation

    def __init__(self, cfg: TrainConfig, listen: str, resume: bool, may_move: bool = False,
                 feed: MetricsFeed | None = None, lock: RunLock | None = None):
        """``listen``: the learner's endpoint; ``may_move``: one chosen for it, not asked for, which the
        learner leaves for a free port if it finds it taken; ``lock``: the run directory's, shared with the
        learner."""
        self.cfg, self.listen, self.resume, self.may_move, self.lock = cfg, listen, resume, may_move, lock
        self.feed = feed or MetricsFeed()
        self.listening = False  # whether the learner has reported the endpoint it listens on
        self.actors = ActorRestarts(cfg)

    def _learner_listens(self, deadline: float) -> None:
        """Once the learner has written the endpoint it listens on: the run's config and banner say it,
        and the actors, importing meanwhile, are told it."""
        try:
            listen = (Path(self.cfg.run_dir) / "endpoint.txt").read_text().strip()
        except FileNotFoundError:
            listen = ""
        if not listen:
            if time.monotonic() > deadline:
                raise TrainingError(f"the learner did not listen within {self.LISTEN_TIMEOUT_S:.0f} s of starting")
            return
        self.listen = self.cfg.listen = listen
        self.listening = True
        try:
            write_json(Path(self.cfg.run_dir) / "config.json", self.cfg.to_dict())
        except OSError as exc:  # the file written at the start stays, with the endpoint asked for
            print(f"zenrl: warning: could not write the endpoint {listen} into config.json ({os_reason(exc)}); "
                  "endpoint.txt names it", file=sys.stderr, flush=True)
        print(f"zenrl: run {self.cfg.run_id}, learner on {listen}, {self.cfg.actors} actor process(es), run dir "
              f"{self.cfg.run_dir}\nzenrl: watch it live with: zenrl watch {self.cfg.run_dir}", flush=True)
        self.actors.assign(listen)

    def run(self) -> dict:
        learner = ChildProcess("learner", "zenrl-learner", config=self.cfg.to_dict(), listen=self.listen,
                               may_move=self.may_move, resume=self.resume, supervisor_pid=os.getpid())
        stop = StopRequested()  # the children sit in sessions of their own: only this process hears Ctrl-C
        try:
            self._supervise(learner, stop)
            self._check_learner(learner)
            summary_path = Path(self.cfg.run_dir) / "summary.json"
            summary = json.loads(summary_path.read_text())
            summary["actor_restarts"] = self.actors.restarts
            try:
                write_json(summary_path, summary)
            except OSError as exc:  # the learner's summary.json stays, without the count of restarts
                print(f"zenrl: warning: could not add actor_restarts ({self.actors.restarts}) to summary.json "
                      f"({os_reason(exc)})", file=sys.stderr, flush=True)
            self.feed.close(summary)
        finally:
            self.feed.close()
        self.feed.raise_for_stop(stop, summary)
        return summary

    def _supervise(self, learner: ChildProcess, stop: StopRequested) -> None:
        """Start the children and watch them until the learner exits, relaying a stop request to it."""
        try:
            (Path(self.cfg.run_dir) / "endpoint.txt").unlink(missing_ok=True)  # the learner writes it as it listens
            learner.start(self.lock)
            self.feed.expect_learner(learner.pid)  # a learner-role message from another process is a stranger's
            deadline = time.monotonic() + self.LISTEN_TIMEOUT_S
            self.actors.spawn()  # told the learner's endpoint once it listens
            while learner.is_alive() and not stop:
                if not self.listening:
                    self._learner_listens(deadline)
                    if self.listening:
                        self.feed.connect(self.listen, self.cfg.run_id, self.cfg.zenoh_config, stop)
                # With sinks, their records (a row per episode and update) are passed on within FEED_POLL_S,
                # so that a callback's stop lands within an update
                learner.join(timeout=(self.FEED_POLL_S if self.feed.sinks else 0.2) if self.listening else 0.02)
                if self.listening:
                    self.actors.check()
                    self.feed.poll(stop)  # a sink's stop request ends the loop as a signal does
            if stop and learner.is_alive():
                print(f"\nzenrl: {stop.signal}: stopping; the learner writes its checkpoint and summary",
                      file=sys.stderr, flush=True)
                learner.request_stop(stop.signal)
                learner.join(timeout=self.STOP_TIMEOUT_S)  # a third signal raises KeyboardInterrupt here
        except KeyboardInterrupt:
            # a warning, which --quiet passes: the run may end without the files of this moment
            print("zenrl: warning: forced to stop: killing the learner and actors; the run keeps the checkpoint "
                  "and summary it had written, which may be older than this moment", file=sys.stderr, flush=True)
            raise
        finally:
            stop.restore()
            self._end(learner)

    def _end(self, learner: ChildProcess) -> None:
        """No child outlives the run: a learner still running here is killed, and the actors are ended
        (``ActorRestarts.stop``)."""
        if learner.popen is not None and learner.is_alive():
            learner.kill()
            learner.join(timeout=5)
        self.actors.stop()
        if learner.popen is not None:
            learner.join(timeout=5)
        for leftover in Path(self.cfg.run_dir).glob(".*.tmp"):  # a learner killed mid-write leaves its temp file
            leftover.unlink(missing_ok=True)
        spans.moment("children ended")

    def _check_learner(self, learner: ChildProcess) -> None:
        """A learner that did not write its summary ends the run with what is true of the run directory."""
        run_dir = Path(self.cfg.run_dir)
        if learner.exitcode == 0 and (run_dir / "summary.json").exists():
            return
        if learner.exitcode == FILES_NOT_WRITTEN:  # its one line, above, names the files and the resume
            error = RunFilesNotWritten(f"the learner could not write every run file in {run_dir} (its line above "
                                       "names them, and what a resume would do)")
            error.said = True
            raise error
        if not self.listening and not (run_dir / "endpoint.txt").exists():
            # A learner that exits by itself says why first; one killed by a signal says nothing
            why = (f"was killed by {signal_name(-learner.exitcode)}" if learner.exitcode < 0 else
                   f"exited with code {learner.exitcode}")
            raise TrainingError(f"the learner {why} before it listened on {self.listen}"
                                f"{' (its error is above)' if learner.exitcode > 0 else ''}")
        if (run_dir / CHECKPOINT).exists():
            raise TrainingError(f"the learner exited with code {learner.exitcode}; its last checkpoint is in "
                                f"{run_dir}: {resume_advice(run_dir)}")
        raise TrainingError(f"the learner exited with code {learner.exitcode} before writing a checkpoint; "
                            f"there is nothing to resume in {run_dir}")
