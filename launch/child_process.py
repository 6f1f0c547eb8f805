"""The handle of one role's interpreter in a processes-mode run, as its supervisor (supervisor.py) holds
it: started (spawn.py), given its role and the run directory's lock, its output passed on, asked to stop.
"""
from __future__ import annotations

import codecs
import json
import signal
import subprocess
import sys
import threading

from zenrl.protocol import spans

from .handover import send_lock
from .runlock import RunLock
from .spawn import start_interpreter, take_early


def signal_name(number: int) -> str:
    """SIGKILL for 9; "signal N" for a number that names none."""
    try:
        return signal.Signals(number).name
    except ValueError:
        return f"signal {number}"


class ChildProcess:
    """A role of a processes-mode run in its own interpreter (``zenrl.launch.child``, ``spawn.start_interpreter``).

    Its output is passed on, as it comes, to this process's ``sys.stdout`` and ``sys.stderr``:
    in a terminal that is the terminal, and in a notebook it is the cell, where the children's
    own file descriptors would never show. A fresh interpreter (not multiprocessing's fork, which
    hangs once a Zenoh session is open, nor its spawn, which re-imports the caller's ``__main__``)
    sees the same ``sys.path`` as this one, never the current directory (``spawn.CHILD_BOOT``).
    """

    def __init__(self, role: str, name: str, **kwargs):
        self.role, self.name, self.kwargs = role, name, kwargs
        self.popen: subprocess.Popen | None = None
        self.forwarders: list[threading.Thread] = []
        self.assigned = False

    def start(self, lock: RunLock | None = None) -> None:
        """Spawn and assign; with ``lock`` (held by this process), share it with the child first (handover.py),
        which holds it then for as long as it lives, and is told so (``lock=True`` among its arguments)."""
        self.spawn()
        if lock is not None and lock.fd is not None:
            try:
                send_lock(self.popen.lock_channel, lock.fd)
                self.kwargs["lock"] = True
            except OSError:  # it died already: its exit is what the supervisor reports
                pass
        self.assign()

    def spawn(self, warm: bool = False) -> None:
        """Start the interpreter (``warm``: importing what the role needs meanwhile); ``assign`` gives it
        its role."""
        self.popen = take_early(self.role) or start_interpreter(self.role if warm else "")
        self.forwarders = [threading.Thread(target=_forward, args=(pipe, stream), daemon=True,
                                            name=f"{self.name}-{stream_name}")
                           for pipe, stream, stream_name in ((self.popen.stdout, "stdout", "out"),
                                                              (self.popen.stderr, "stderr", "err"))]
        for thread in self.forwarders:
            thread.start()

    def assign(self, **kwargs) -> None:
        """Hand the interpreter its role, with ``kwargs`` added to the role's arguments."""
        self.kwargs.update(kwargs)
        self.assigned = True
        spans.moment(f"{self.name} assigned")
        try:
            self.popen.stdin.write((json.dumps({"role": self.role, "kwargs": self.kwargs}) + "\n").encode())
            self.popen.stdin.flush()  # stdin stays open: it carries stop requests, and its end means we are gone
        except (BrokenPipeError, ValueError):  # it died already: restarted like any actor that exits
            pass
        self.popen.lock_channel.close()  # what was sent on it stays queued for the child

    def request_stop(self, reason: str) -> None:
        """Ask the child to stop as a signal would. A pipe, not a signal: nothing is lost while the child
        is still starting up, and a child busy with its final save reads it as just one more request.
        One without a role yet has nothing to save: it is killed."""
        if not self.assigned:
            self.popen.kill()
            return
        try:
            self.popen.stdin.write(f"{reason}\n".encode())
            self.popen.stdin.flush()
        except (BrokenPipeError, ValueError):  # it has exited already
            pass

    @property
    def pid(self) -> int:
        return self.popen.pid

    @property
    def exitcode(self) -> int | None:
        return self.popen.poll()

    def is_alive(self) -> bool:
        return self.popen.poll() is None

    def join(self, timeout: float | None = None) -> None:
        try:
            self.popen.wait(timeout)
        except subprocess.TimeoutExpired:
            return
        for thread in self.forwarders:  # the rest of its output, before anything prints after it
            thread.join(timeout=1.0)

    def kill(self) -> None:
        self.popen.kill()


def _forward(pipe, stream_name: str) -> None:
    """Copy a child's output to ``sys.<stream_name>`` as it arrives (progress lines end in \\r, not
    \\n, in a terminal, so this copies what it reads, not lines)."""
    decoder = codecs.getincrementaldecoder("utf-8")(errors="replace")
    while data := pipe.read1(65536):
        stream = getattr(sys, stream_name)
        try:
            stream.write(decoder.decode(data))
            stream.flush()
        except (ValueError, OSError):  # the stream was closed under us (interpreter shutdown)
            return
    pipe.close()

