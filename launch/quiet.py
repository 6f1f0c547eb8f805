"""``--quiet`` and ``quiet=True``: nothing on standard output, and on standard error only what reports a
problem.

A run prints from many places: the banner, the progress lines (the learner's, in a processes run from
its own interpreter, copied here by the supervisor's forwarders), the notices of a restart or a stop.
``quiet_output`` replaces ``sys.stdout`` and ``sys.stderr`` while it lasts, so every one of them goes
through it, the children's copied output too: standard output is dropped, and of standard error only
the lines that name an error or a warning pass, with any Python traceback whole. What the command
prints after it (its one-line error, ``--json``'s summary) is printed as usual.
"""
from __future__ import annotations

import re
import sys
import threading
from contextlib import contextmanager

from zenrl.algos import ConfigError

PROBLEM = re.compile(r"\b(error|warning)\b", re.IGNORECASE)
TRACEBACK = "Traceback (most recent call last):"
MOST_PENDING = 64 * 1024  # characters of an unfinished line kept: output without newlines cannot grow memory


class Discarded:
    """A text stream that drops what is written to it."""

    def write(self, text: str) -> int:
        return len(text)

    def flush(self) -> None:
        pass

    def isatty(self) -> bool:
        return False


class ProblemsOnly(Discarded):
    """A text stream that passes on to ``stream`` the whole lines that name an error or a warning, and
    every line of a traceback (from its first line to the exception's, the first that is not
    indented), and drops the rest. Forwarders of several children write to it at once: a lock keeps
    their lines whole."""

    def __init__(self, stream):
        self.stream, self.pending, self.in_traceback = stream, "", False
        self.lock = threading.Lock()

    def write(self, text: str) -> int:
        with self.lock:
            *lines, self.pending = (self.pending + text).split("\n")
            self.pending = self.pending[-MOST_PENDING:]
            for line in lines:
                self._line(line)
        return len(text)

    def _line(self, line: str) -> None:
        line = line.rsplit("\r", 1)[-1]  # a line rewritten in place: what shows last
        if line.startswith(TRACEBACK):
            self.in_traceback = True
        elif self.in_traceback and line and not line[0].isspace():
            self.in_traceback = False  # the exception's own line ends the traceback
            self.stream.write(line + "\n")
            return
        if self.in_traceback or PROBLEM.search(line):
            self.stream.write(line + "\n")

    def close_line(self) -> None:
        """Pass on an unfinished last line, if it reports a problem."""
        with self.lock:
            if self.pending:
                self._line(self.pending)
                self.pending = ""

    def flush(self) -> None:
        self.stream.flush()


@contextmanager
def quiet_output(quiet: bool = True):
    """While it lasts, and when ``quiet``: ``sys.stdout`` drops everything, ``sys.stderr`` passes only
    problems (``ProblemsOnly``)."""
    if not quiet:
        yield
        return
    saved = sys.stdout, sys.stderr
    problems = ProblemsOnly(sys.stderr)
    sys.stdout, sys.stderr = Discarded(), problems
    try:
        yield
    finally:
        problems.close_line()
        sys.stdout, sys.stderr = saved
        sys.stderr.flush()


def check_quiet(quiet) -> bool:
    """``quiet`` of ``zenrl.train``: True or False, nothing else (``verbose=0`` is Stable-Baselines3's)."""
    if not isinstance(quiet, bool):
        raise ConfigError(f"quiet must be True or False, got {quiet!r}")
    return quiet
