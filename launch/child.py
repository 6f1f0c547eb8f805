"""``python -m zenrl.launch.child``: a learner or an actor process of a ``processes`` run.

The supervisor starts each role as a fresh interpreter that imports only zenrl (never the caller's
``__main__``, which multiprocessing's spawn would re-import: a notebook has none to import, and a
script without a main guard would start training again). The role and its arguments arrive as one
JSON object on standard input.
"""
import signal

# First of all, before the imports that take a second or two: a stop signal from now on is noted,
# never a KeyboardInterrupt traceback (the supervisor started this process with both ignored).
_received: list[str] = []
for _sig in (signal.SIGINT, signal.SIGTERM):
    signal.signal(_sig, lambda signum, _frame: _received.append(signal.Signals(signum).name))

import json  # noqa: E402
import os  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402


class _OutputThatOutlivesTheReader:
    """sys.stdout / sys.stderr of a child whose output the supervisor reads through a pipe. If the
    supervisor dies (even by SIGKILL), writing to the pipe raises BrokenPipeError; the child must still
    write its checkpoint and summary, so from then on its output goes nowhere."""

    def __init__(self, stream):
        self.stream = stream

    def write(self, text: str) -> int:
        try:
            return self.stream.write(text)
        except (BrokenPipeError, OSError, ValueError):
            self._drop()
            return len(text)

    def flush(self) -> None:
        try:
            self.stream.flush()
        except (BrokenPipeError, OSError, ValueError):
            self._drop()

    def _drop(self) -> None:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, self.stream.fileno())  # the interpreter's own flush at exit goes there too
        os.close(devnull)
        self.stream = open(os.devnull, "w")

    def isatty(self) -> bool:
        return False

    def __getattr__(self, name):
        return getattr(self.stream, name)


def main() -> None:
    sys.stdout, sys.stderr = _OutputThatOutlivesTheReader(sys.stdout), _OutputThatOutlivesTheReader(sys.stderr)
    spec = json.loads(sys.stdin.readline())
    from zenrl.launch import train
    kwargs = spec["kwargs"]
    stop = train.StopRequested(kwargs.get("supervisor_pid"), received=tuple(_received))
    threading.Thread(target=_read_stop_requests, args=(stop,), daemon=True, name="stop-requests").start()
    role = {"learner": train.learner_main, "actor": train.actor_main}[spec["role"]]
    role(**kwargs, stop=stop)


def _read_stop_requests(stop) -> None:
    """Each line the supervisor writes is a stop request (the name of the signal it got); the end of
    standard input means the supervisor is gone, even if it was killed with SIGKILL."""
    for line in sys.stdin:
        stop.signals.append(line.strip() or "stop requested")
    stop.gone = True


if __name__ == "__main__":
    main()
