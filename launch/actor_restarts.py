"""A processes-mode run's actor processes, each restarted when it dies::

    actors = ActorRestarts(cfg)
    actors.spawn()            # their interpreters import while the learner starts
    actors.assign(listen)     # once the learner listens: each told its role and the learner's endpoint
    actors.check()            # now and then: a dead actor's restart is scheduled, a due one started
    actors.restarts           # how many were restarted
    actors.stop()             # as the run ends: each asked to stop, a straggler killed
"""
from __future__ import annotations

import os
import sys
import time

from zenrl.algos import TrainConfig

from .child_process import ChildProcess


class ActorRestarts:
    """The actors of one run (``processes``, by actor id) and the bookkeeping of their restarts.

    An actor that exits or is killed is restarted after a backoff (0.5 s, doubling to 8 s while it keeps
    dying young) and rejoins with the current weights; one that obeyed a Stop is restarted if the learner
    is still running 10 s later (the Stop was not the learner's)."""

    BACKOFF_S = (0.5, 8.0)
    HEALTHY_S = 30.0  # an actor that lived this long starts its backoff afresh
    STOPPED_GRACE_S = 10.0
    STOP_GRACE_S = 3.0  # for the actors to obey a stop request, before SIGKILL

    def __init__(self, cfg: TrainConfig):
        self.cfg = cfg
        self.listen = ""  # the learner's endpoint, once it listens
        self.restarts = 0
        self.processes: dict[int, ChildProcess] = {}
        self.started_at: dict[int, float] = {}
        self.backoff: dict[int, float] = {}
        self.restart_at: dict[int, float] = {}

    def spawn(self) -> None:
        """Each actor's interpreter, importing until ``assign`` tells it the learner's endpoint."""
        for actor_id in range(self.cfg.actors):
            self.processes[actor_id] = ChildProcess("actor", f"zenrl-actor-{actor_id}", supervisor_pid=os.getpid(),
                                                    actor_id=actor_id)
            self.processes[actor_id].spawn(warm=True)

    def assign(self, listen: str) -> None:
        """Tell each actor its role and ``listen``, the endpoint the learner listens on (a restarted actor
        connects to it too)."""
        self.listen = listen
        for actor_id, process in self.processes.items():
            process.assign(config=self.cfg.to_dict(), connect=listen)
            self.started_at[actor_id] = time.monotonic()

    def _start(self, actor_id: int) -> None:
        process = ChildProcess("actor", f"zenrl-actor-{actor_id}", config=self.cfg.to_dict(), connect=self.listen,
                               actor_id=actor_id, supervisor_pid=os.getpid())
        process.start()
        self.processes[actor_id], self.started_at[actor_id] = process, time.monotonic()

    def check(self) -> None:
        """Schedule the restart of each actor that has died, and start those whose time has come."""
        now = time.monotonic()
        for actor_id, process in self.processes.items():
            if process.is_alive() or actor_id in self.restart_at:
                continue
            if process.exitcode == 0:
                # It obeyed a Stop. The learner's own is followed by its exit within seconds; a learner
                # still running after STOPPED_GRACE_S never sent it (a stranger can publish a Stop).
                self.restart_at[actor_id] = now + self.STOPPED_GRACE_S
                print(f"zenrl: actor {actor_id} was told to stop; restarting it in {self.STOPPED_GRACE_S:.0f} s "
                      "unless the run ends", file=sys.stderr, flush=True)
                continue
            lived = now - self.started_at[actor_id]
            delay = self.BACKOFF_S[0] if lived > self.HEALTHY_S else min(
                self.backoff.get(actor_id, self.BACKOFF_S[0] / 2) * 2, self.BACKOFF_S[1])
            self.backoff[actor_id] = delay
            self.restart_at[actor_id] = now + delay
            print(f"zenrl: actor {actor_id} exited (code {process.exitcode}); restarting in {delay:.1f} s",
                  file=sys.stderr, flush=True)
        for actor_id, when in list(self.restart_at.items()):
            if now >= when:
                del self.restart_at[actor_id]
                self._start(actor_id)
                self.restarts += 1

    def stop(self) -> None:
        """End every actor: each is asked to stop through its standard input, which is how an actor ends
        (the learner's own Stop takes STOP_CONFIRM_S of its silence to obey), one still running after
        STOP_GRACE_S is killed, and each is reaped."""
        for process in self.processes.values():
            process.request_stop("SIGTERM")
        deadline = time.monotonic() + self.STOP_GRACE_S
        for process in self.processes.values():
            process.join(timeout=max(0.0, deadline - time.monotonic()))
            if process.is_alive():
                process.kill()
        for process in self.processes.values():
            if process.popen is not None:
                process.join(timeout=5)
