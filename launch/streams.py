"""Output streams that a training run survives losing."""
from __future__ import annotations

import os
import sys


class OutputThatOutlivesItsReader:
    """sys.stdout / sys.stderr whose reader may go: a supervisor that dies (even by SIGKILL), or a
    pipe into ``head``. Writing would raise BrokenPipeError in the middle of training; the run must
    still write its checkpoint and summary, so from then on its output goes nowhere."""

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
        try:  # what it wraps: a terminal keeps its one-line progress (\r), a pipe gets lines
            return self.stream.isatty()
        except (ValueError, OSError):
            return False

    def __getattr__(self, name):
        return getattr(self.stream, name)


def outlive_readers() -> None:
    """From now on, a closed stdout or stderr (broken pipe) silences this process instead of ending it."""
    if not isinstance(sys.stdout, OutputThatOutlivesItsReader):
        sys.stdout = OutputThatOutlivesItsReader(sys.stdout)
    if not isinstance(sys.stderr, OutputThatOutlivesItsReader):
        sys.stderr = OutputThatOutlivesItsReader(sys.stderr)
