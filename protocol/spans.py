"""Where a process's time goes, for ``python -m bench.profile``: off unless ZENRL_SPANS names a folder,
which every process a run starts inherits.

    with spans.span("decode"):         # its seconds go to "decode": a total and a count
        chunk = decode_chunk(payload, limits)
    spans.moment("first chunk sent")   # the first time this happens, on the wall clock
    spans.write()                      # FOLDER/<process name>-<pid>.json, as the process ends

A span's seconds are its own: the seconds of spans opened inside it go to theirs (an update's gradient
steps to "gradient step", the rest to "update"), so the totals of one process never overlap. Each name
also keeps the wall-clock time it first began and last ended. The record holds two moments of its own:
"launched", when the parent started this interpreter (ZENRL_SPANS_LAUNCHED, which the parent sets), and
"first line", when the interpreter began running zenrl (``zenrl._first_line_at``). Spans are the main
thread's: the stack of open spans is one.

Off, ``span`` hands out one shared context that does nothing and ``moment`` returns at once, so the
instrumented code pays a call and learns the same, bit for bit. ``recording()`` records in this process
for a while (the bench's bare gradient steps, the tests).
"""
from __future__ import annotations

import atexit
import contextlib
import json
import os
import sys
import time
from pathlib import Path

ENV = "ZENRL_SPANS"  # the folder a profiled process writes its record to
LAUNCHED_ENV = "ZENRL_SPANS_LAUNCHED"  # time.time() when the parent launched this interpreter

OFF = contextlib.nullcontext()


class Recorder:
    """One process's spans and moments (see the module's docstring)."""

    def __init__(self, name: str = "process"):
        self.name = name
        self.wall_offset = time.time() - time.perf_counter()  # perf_counter -> wall clock
        self.totals: dict[str, list[float]] = {}  # name -> [own seconds, count, first start, last end]
        self.moments: dict[str, float] = {}  # name -> wall clock, its first time
        self.open: list[list[float]] = []  # the spans open: [start, seconds of the spans inside it]

    def begin(self) -> None:
        self.open.append([time.perf_counter(), 0.0])

    def end(self, name: str) -> None:
        now = time.perf_counter()
        start, inside = self.open.pop()
        if self.open:
            self.open[-1][1] += now - start
        entry = self.totals.get(name)
        if entry is None:
            self.totals[name] = [now - start - inside, 1, start, now]
        else:
            entry[0] += now - start - inside
            entry[1] += 1
            entry[3] = now

    def note(self, name: str, wall: float | None = None) -> None:
        self.moments.setdefault(name, time.time() if wall is None else wall)

    def seconds(self, name: str) -> float:
        return self.totals[name][0] if name in self.totals else 0.0

    def count(self, name: str) -> int:
        return int(self.totals[name][1]) if name in self.totals else 0

    def record(self) -> dict:
        """The record as JSON holds it: wall-clock times, seconds and counts."""
        return {"name": self.name, "pid": os.getpid(), "moments": dict(self.moments),
                "spans": {name: {"seconds": own, "count": int(count), "first_start": self.wall_offset + first,
                                 "last_end": self.wall_offset + last}
                          for name, (own, count, first, last) in self.totals.items()}}


class _Span:
    __slots__ = ("recorder", "name")

    def __init__(self, recorder: Recorder, name: str):
        self.recorder, self.name = recorder, name

    def __enter__(self) -> None:
        self.recorder.begin()

    def __exit__(self, *_exc) -> bool:
        self.recorder.end(self.name)
        return False


_recorder: Recorder | None = None
_folder = ""


def enabled() -> bool:
    return _recorder is not None


def span(name: str):
    """A context whose seconds count as ``name``'s (nothing at all when off)."""
    return OFF if _recorder is None else _Span(_recorder, name)


def moment(name: str) -> None:
    """Note the first time ``name`` happens."""
    if _recorder is not None:
        _recorder.note(name)


def name_process(name: str) -> None:
    """What this process's record is called ("command", "learner", "actor-0")."""
    if _recorder is not None:
        _recorder.name = name


def write() -> None:
    """Write this process's record (with the moment "exit", now) to the folder ZENRL_SPANS names."""
    if _recorder is None or not _folder:
        return
    _recorder.note("exit")
    path = Path(_folder) / f"{_recorder.name}-{os.getpid()}.json"
    path.write_text(json.dumps(_recorder.record()))


@contextlib.contextmanager
def recording(name: str = "process"):
    """Record in this process until the block ends; yields the Recorder (written nowhere)."""
    global _recorder
    saved, _recorder = _recorder, Recorder(name)
    try:
        yield _recorder
    finally:
        _recorder = saved


def _start_from_environment() -> None:
    global _recorder, _folder
    _folder = os.environ.get(ENV, "")
    if not _folder:
        return
    _recorder = Recorder()
    first_line = getattr(sys.modules.get("zenrl"), "_first_line_at", None)
    if first_line is not None:
        _recorder.note("first line", first_line)
    if os.environ.get(LAUNCHED_ENV):
        _recorder.note("launched", float(os.environ[LAUNCHED_ENV]))
    atexit.register(write)  # a process that ends without its entry point's write (os._exit skips this)


_start_from_environment()
