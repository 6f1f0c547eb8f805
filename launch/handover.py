"""The run directory's lock, shared with the learner's process: the process that writes the run's files
holds the lock for as long as it can write them, even once its supervisor is gone.

An flock belongs to an open file, and every process with a descriptor of that file holds it. So the
supervisor passes its descriptor of RUN_DIR/.lock to the learner over a Unix socket (SCM_RIGHTS) that
each child interpreter is started with (its interpreter starts before the run directory is known, so it
cannot simply inherit it). Killed, the supervisor lets go of nothing: the learner holds the lock until
it exits, and no resume can take the directory while it may still write there::

    popen = start_interpreter()             # spawn.py: with its end of the channel
    send_lock(popen, lock)                  # the supervisor, before it hands the learner its role
    lock = receive_lock()                   # the learner, before it writes any file (None: no lock)

Only the standard library: spawn.py uses it before the command has imported anything else.
"""
from __future__ import annotations

import os
import select
import socket

CHANNEL_ENV = "ZENRL_LOCK_CHANNEL"  # the descriptor number of the child's end, in the child
RECEIVE_S = 30.0  # the supervisor sends the lock before the role, so it is there at once


def open_channel() -> tuple[socket.socket, socket.socket]:
    """(the parent's end, the child's end): the child's is passed to the child (``pass_fds``), then closed here."""
    return socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)


def send_lock(channel: socket.socket | None, fd: int) -> None:
    """Pass the lock's descriptor ``fd`` to the child at the other end of ``channel``."""
    if channel is not None:
        socket.send_fds(channel, [b"L"], [fd])


def receive_lock(path, timeout_s: float = RECEIVE_S):
    """The lock the supervisor passed (a ``RunLock`` of ``path``, RUN_DIR/.lock), or None without a
    channel; RuntimeError when none comes within ``timeout_s`` or it is not a lock of ``path``."""
    number = os.environ.get(CHANNEL_ENV, "")
    if not number.isdigit():
        return None
    from .runlock import RunLock  # not at import: spawn.py imports this module before anything else
    with socket.socket(fileno=int(number)) as channel:
        if not select.select([channel], [], [], timeout_s)[0]:
            raise RuntimeError(f"the supervisor did not pass the lock of {path} within {timeout_s:.0f} s")
        _, fds, _, _ = socket.recv_fds(channel, 1, 1)
    if not fds:
        raise RuntimeError(f"the supervisor passed no lock of {path}: it has gone")
    return RunLock.adopt(fds[0], path)
