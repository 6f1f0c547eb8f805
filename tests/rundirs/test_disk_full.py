"""A full disk, or a run directory made read-only, mid-run: the learner says so in one line per file
and reason, trains on, retries what it can at the next period, and ends with one line naming what it
could not write (the summary written if it can be), never a traceback. The disk fills in the tests by
a write that fails as the system's does (os.write and os.open raising ENOSPC or EROFS for the run
directory's files), so they need no root; a processes-mode run meets a real limit (RLIMIT_FSIZE)."""
from __future__ import annotations

import errno
import os
from pathlib import Path

import pytest

from zenrl.learner import run_files
from zenrl.learner.metrics_file import check_metrics
from zenrl.learner.metrics_log import MetricsLog
from zenrl.learner.run_files import FailedWrites

REAL_WRITE, REAL_OPEN = os.write, os.open
class Disk:
    """The run directory's disk as the tests fill it: while ``full``, a write to one of its files (or
    only to those whose names start with one of ``only``) raises OSError(``errno``); with ``readonly``
    creating a file there raises it too."""

    def __init__(self, run_dir: Path):
        self.run_dir = str(run_dir.resolve())
        self.full = False
        self.readonly = False
        self.errno = errno.ENOSPC
        self.only: tuple[str, ...] = ()
        self.refused = 0

    def ours(self, path: str) -> bool:
        name = Path(path).name.lstrip(".")  # a temporary file is .checkpoint.pt.<random>.tmp
        return path.startswith(self.run_dir + os.sep) and (not self.only or name.startswith(self.only))

    def write(self, fd: int, data) -> int:
        if self.full:
            try:
                path = os.readlink(f"/proc/self/fd/{fd}")
            except OSError:
                path = ""
            if self.ours(path):
                self.refused += 1
                raise OSError(self.errno, os.strerror(self.errno))
        return REAL_WRITE(fd, data)

    def open(self, path, flags, *args, **kwargs):
        if self.readonly and flags & os.O_CREAT and self.ours(os.path.abspath(os.fspath(path))):
            raise OSError(self.errno, os.strerror(self.errno), os.fspath(path))
        return REAL_OPEN(path, flags, *args, **kwargs)


def said(err: str, text: str) -> list[str]:
    return [line for line in err.splitlines() if text in line]


# --- atomic writes ---------------------------------------------------------------------------------

@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EROFS, errno.EDQUOT])
def test_a_failed_atomic_write_keeps_the_old_file_and_leaves_no_temporary_file(tmp_path, monkeypatch, code):
    path = tmp_path / "run" / "checkpoint.pt"
    path.parent.mkdir()
    run_files.atomic_write_bytes(path, b"the checkpoint before")
    disk = Disk(path.parent)
    monkeypatch.setattr(os, "write", disk.write)
    disk.full, disk.errno = True, code
    with pytest.raises(OSError) as raised:
        run_files.atomic_write_bytes(path, b"x" * 100_000)
    assert raised.value.errno == code and disk.refused
    assert path.read_bytes() == b"the checkpoint before"
    assert sorted(p.name for p in path.parent.iterdir()) == ["checkpoint.pt"]


def test_a_write_cut_short_by_the_disk_is_finished_by_later_writes(tmp_path, monkeypatch):
    writes = []

    def short_write(fd, data):  # the system may write part of a buffer, then the rest
        writes.append(len(data))
        return REAL_WRITE(fd, bytes(data[:7]))
    monkeypatch.setattr(os, "write", short_write)
    run_files.atomic_write_bytes(tmp_path / "a.json", b"0123456789" * 3)
    assert (tmp_path / "a.json").read_bytes() == b"0123456789" * 3 and len(writes) == 5


# --- what is said ----------------------------------------------------------------------------------

def test_a_failing_file_is_said_once_per_reason_and_once_when_it_is_written_again(tmp_path):
    lines = []
    writes = FailedWrites(tmp_path, say=lines.append)

    def full_disk():
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    for _ in range(50):  # every period of a long stretch of full disk
        assert not writes.attempt("checkpoint.pt", full_disk, then="tried again later")
    assert lines == [f"zenrl: cannot write checkpoint.pt in {tmp_path}: No space left on device; tried again later"]
    writes.failed("checkpoint.pt", OSError(errno.EROFS, os.strerror(errno.EROFS)), then="tried again later")
    assert len(lines) == 2 and "Read-only file system" in lines[1]
    assert writes.attempt("checkpoint.pt", lambda: None, then="")
    assert writes.attempt("checkpoint.pt", lambda: None, then="")
    assert lines[2:] == [f"zenrl: checkpoint.pt in {tmp_path} is written again"]


def test_metrics_rows_wait_while_the_disk_is_full_and_are_written_in_order_after(tmp_path, monkeypatch):
    disk = Disk(tmp_path)
    monkeypatch.setattr(os, "write", disk.write)
    lines = []
    log = MetricsLog(tmp_path / "metrics.csv", ("loss",), flush_every_s=0.0,
                     failures=FailedWrites(tmp_path, say=lines.append))
    log.write({"kind": "update", "wall_s": 0.1, "env_steps": 1, "loss": 0.5})
    disk.full = True
    for step in range(2, 200):
        log.write({"kind": "update", "wall_s": 0.1, "env_steps": step, "loss": 0.5})
    assert len(said("\n".join(lines), "cannot write metrics.csv")) == 1 and disk.refused > 100
    assert log.flush() is not None
    disk.full = False
    assert log.close() is None
    check_metrics(tmp_path / "metrics.csv", log.columns)
    steps = [line.split(",")[2] for line in (tmp_path / "metrics.csv").read_text().splitlines()[1:]]
    assert steps == [str(s) for s in range(1, 200)]
    assert lines[-1].endswith("metrics.csv in " + str(tmp_path) + " is written again")


def test_metrics_rows_waiting_are_bounded_and_the_drop_is_said(tmp_path, monkeypatch):
    disk = Disk(tmp_path)
    monkeypatch.setattr(os, "write", disk.write)
    lines = []
    log = MetricsLog(tmp_path / "metrics.csv", (), flush_every_s=0.0, backlog_bytes=1 << 16,
                     failures=FailedWrites(tmp_path, say=lines.append))
    disk.full = True
    for step in range(5000):
        log.write({"kind": "episode", "wall_s": 0.1, "env_steps": step, "episode_return": -500.0})
    assert len(log.pending) <= 1 << 16 and log.dropped > 2000
    assert len(said("\n".join(lines), "rows from now on are dropped")) == 1
    disk.full = False
    assert log.close() is None
    rows = (tmp_path / "metrics.csv").read_text().splitlines()[1:]
    assert len(rows) == 5000 - log.dropped and [r.split(",")[2] for r in rows] == [str(s) for s in range(len(rows))]


def test_a_row_cut_by_a_full_disk_is_taken_back_and_written_whole_when_there_is_room(tmp_path, monkeypatch):
    log = MetricsLog(tmp_path / "metrics.csv", (), flush_every_s=3600)
    for step in range(10):
        log.write({"kind": "episode", "wall_s": 0.1, "env_steps": step, "episode_return": -1.0})
    calls = []

    def fill_midway(fd, data):  # room for part of the rows, then none
        calls.append(len(data))
        if len(calls) == 1:
            return REAL_WRITE(fd, bytes(data[:len(data) // 2 + 3]))
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    monkeypatch.setattr(os, "write", fill_midway)
    assert log.flush() is not None
    meanwhile = (tmp_path / "metrics.csv").read_text()  # what a reader (or the run's end) finds: whole rows
    assert meanwhile.endswith("\n") and 1 < len(meanwhile.splitlines()) < 11, meanwhile
    check_metrics(tmp_path / "metrics.csv", log.columns)
    monkeypatch.setattr(os, "write", REAL_WRITE)
    assert log.close() is None
    check_metrics(tmp_path / "metrics.csv", log.columns)
    assert [r.split(",")[2] for r in (tmp_path / "metrics.csv").read_text().splitlines()[1:]] == \
        [str(s) for s in range(10)]


# --- a run -----------------------------------------------------------------------------------------
