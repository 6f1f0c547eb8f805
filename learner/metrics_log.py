"""metrics.csv as the learner writes it: a fixed header, then rows appended as the run makes them.

    log = MetricsLog(run_dir / "metrics.csv", updater.metric_names, failures=writes)
    log.write(stats.row("update", metrics))   # flushed every flush_every_s; a row that cannot be written waits
    error = log.flush()                        # before a checkpoint: every row up to it on disk (None), or why not
    error = log.close()
"""
from __future__ import annotations

import csv
import errno
import io
import os
import time
from collections.abc import Callable
from pathlib import Path

from .run_files import FailedWrites, RunFilesNotWritten, atomic_write_bytes, os_reason

METRICS_BACKLOG_BYTES = 32 << 20  # rows kept in memory while metrics.csv cannot be written


def open_metrics_log(run_dir: Path, metric_names: tuple[str, ...], failures: FailedWrites,
                     keep_until_env_steps: int | None, clock: Callable[[], float]) -> MetricsLog:
    """The run directory's metrics.csv (see MetricsLog), or RunFilesNotWritten saying why it cannot be
    written at all."""
    try:
        return MetricsLog(run_dir / "metrics.csv", metric_names, failures=failures,
                          keep_until_env_steps=keep_until_env_steps, clock=clock)
    except OSError as exc:
        raise RunFilesNotWritten(f"cannot write metrics.csv in {run_dir}: {os_reason(exc)}") from None


class MetricsLog:
    """metrics.csv: one row per finished episode (kind=episode), per update (kind=update) and per
    greedy evaluation during training (kind=eval, with --eval-every).

    Rows are appended and flushed at most every ``flush_every_s`` seconds, so a crash loses at most
    that much; the header is fixed at start so pandas reads the file at any moment. Rows that cannot
    be written (a full disk) wait in memory, up to ``backlog_bytes``, for the next flush; rows beyond
    that are dropped and counted in ``dropped``. Either is said through ``failures``, once.
    """

    BASE_COLUMNS = ("kind", "wall_s", "env_steps", "updates", "weights_version", "episode_return",
                    "episode_length", "eval_mean", "eval_std")

    def __init__(self, path: Path, metric_names: tuple[str, ...], flush_every_s: float = 2.0,
                 keep_until_env_steps: int | None = None, failures: FailedWrites | None = None,
                 backlog_bytes: int = METRICS_BACKLOG_BYTES, clock: Callable[[], float] = time.monotonic):
        """``keep_until_env_steps`` (on resume): keep the rows of an existing file up to that env step,
        the checkpoint's, and append after them; rows logged after the checkpoint are history that the
        resumed run will redo. ``clock``: the seconds ``flush_every_s`` counts. OSError when the file
        cannot be written at all."""
        self.path = Path(path)
        self.columns = self.BASE_COLUMNS + tuple(n for n in metric_names if n not in self.BASE_COLUMNS)
        text = io.StringIO()
        header = csv.DictWriter(text, fieldnames=self.columns, extrasaction="raise")
        header.writeheader()
        if keep_until_env_steps is not None:
            header.writerows(self._rows_until(self.path, keep_until_env_steps))
        atomic_write_bytes(self.path, text.getvalue().encode())
        # the file just renamed into place, never one a link put there since
        self.fd: int | None = os.open(self.path, os.O_WRONLY | os.O_APPEND | getattr(os, "O_NOFOLLOW", 0))
        self._line = io.StringIO()
        self.writer = csv.DictWriter(self._line, fieldnames=self.columns, extrasaction="raise")
        self.pending = bytearray()  # rows written here and not yet to the file, a partly written one first
        self.backlog_bytes, self.dropped = backlog_bytes, 0
        self.failures = failures if failures is not None else FailedWrites(self.path.parent)
        self.flush_every_s, self.clock = flush_every_s, clock
        self._last_flush = clock()

    def _rows_until(self, path: Path, env_steps: int) -> list[dict]:
        if not path.exists():
            return []
        with open(path, newline="") as f:
            reader = csv.DictReader(f)
            if tuple(reader.fieldnames or ()) != self.columns:
                raise ValueError(f"{path} has other columns than this run logs; is it the same algorithm?")
            # A crash can cut the last line short: such a row has missing fields and is dropped.
            return [row for row in reader
                    if None not in row.values() and row["env_steps"] and int(row["env_steps"]) <= env_steps]

    def write(self, row: dict) -> None:
        self._line.seek(0)
        self._line.truncate()
        self.writer.writerow(row)
        line = self._line.getvalue().encode()
        if len(self.pending) + len(line) <= self.backlog_bytes:
            self.pending += line
        else:
            if not self.dropped:
                self.failures.say(f"zenrl: {self.path.name} in {self.path.parent}: {self.backlog_bytes >> 20} MiB "
                                  "of rows wait to be written; rows from now on are dropped until they are")
            self.dropped += 1
        if self.clock() - self._last_flush > self.flush_every_s:
            error = self.flush()
            if error is not None:
                self.failures.failed(self.path.name, error, "its rows wait in memory and training goes on; the "
                                                            "next flush tries again")

    def flush(self) -> OSError | None:
        """Write the rows that wait; the OSError when some could not be written (they wait on). Nothing
        is said here: the caller knows what follows."""
        self._last_flush = self.clock()
        while self.pending and self.fd is not None:
            try:
                written = os.write(self.fd, self.pending)
            except OSError as exc:
                return exc
            whole = self.pending.rfind(b"\n", 0, written) + 1
            if whole < written:  # a short write (the disk filled mid-row): the file keeps whole rows only
                try:
                    os.ftruncate(self.fd, os.lseek(self.fd, 0, os.SEEK_END) - (written - whole))
                except OSError as exc:
                    return exc
                del self.pending[:whole]
                return OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            del self.pending[:written]
        if self.pending:  # closed with rows that never reached the file
            return OSError(0, "closed before its rows could be written")
        self.failures.written(self.path.name)
        return None

    def close(self) -> OSError | None:
        """Flush and close; the OSError when rows could not be written (they are lost)."""
        error = self.flush()
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None
        return error
