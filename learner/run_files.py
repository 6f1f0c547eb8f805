"""The run directory's files: the names of those that hold tensors, and writes that a crash never leaves
half-written. Nothing here needs torch, so the commands that read or supervise a run import none;
checkpoints.py writes and reads the checkpoints themselves, with torch."""
from __future__ import annotations

import json
import math
import os
import stat
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

CHECKPOINT = "checkpoint.pt"  # the learner's state, which a resumed run continues from
BEST = "best.pt"  # the checkpoint of the best periodic evaluation (best.py)
VISITED = "visited.npz"  # the visited-states sample (visited.py)


class RunFileError(ValueError):
    """A run file that cannot be used; the message names the file and what is wrong with it."""


class RunFilesNotWritten(RunFileError):
    """Run files that could not be written (a full disk, a directory made read-only); the message names
    the directory, the files and the system's reason."""


def os_reason(exc: OSError) -> str:
    """The system's reason for a failed write, without the file name the message gives already."""
    return exc.strerror or type(exc).__name__


def _file_mode() -> int:
    """What open() would give a new file under this process's umask (mkstemp gives 0600)."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def check_regular_file(path: Path) -> None:
    """RunFileError unless ``path``, where it exists, is a regular file (or a link to one): a FIFO or a
    device (/dev/zero) under a run file's name would block or never end a reader."""
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        return
    except OSError as exc:
        raise RunFileError(f"{path}: cannot be read ({os_reason(exc)})") from None
    if not stat.S_ISREG(mode):
        raise RunFileError(f"{path}: not a regular file, which every run file is")


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write to a temporary file in the same directory, fsync, rename over ``path``, fsync the directory
    (so the rename itself survives a power cut). The file gets the umask's usual mode, so a teammate
    on a shared machine can read the run.

    A write that fails (OSError: a full disk, a directory made read-only) leaves ``path`` as it was and
    removes its temporary file."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        try:
            os.fchmod(fd, _file_mode())
            write_all(fd, data)
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        try:
            Path(tmp).unlink(missing_ok=True)
        except OSError:  # a directory made read-only keeps it; the supervisor sweeps .*.tmp at the end
            pass
        raise
    directory = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(directory)
    finally:
        os.close(directory)


def write_all(fd: int, data: bytes) -> None:
    """Write ``data`` to ``fd`` through as many os.write calls as it takes (the system may write part of
    a buffer); OSError when one fails, after whatever the earlier ones wrote."""
    view, written = memoryview(data), 0
    while written < len(view):
        written += os.write(fd, view[written:])


def write_json(path: Path, obj) -> None:
    atomic_write_bytes(path, (json.dumps(obj, indent=2, sort_keys=True) + "\n").encode())


# A run's JSON files are small and shallow (summary.json nests three levels): more is no run's file, and
# a deep one would overflow the parser's recursion
MOST_JSON_BYTES = 16 << 20
MOST_JSON_DEPTH = 32


def read_json(path: Path) -> dict:
    """A JSON object from a run file; RunFileError naming the file, and the line for bad JSON, and for
    one larger or deeper than a run writes."""
    path = Path(path)
    check_regular_file(path)
    try:
        with open(path, "rb") as f:
            data = f.read(MOST_JSON_BYTES + 1)
    except FileNotFoundError:
        raise RunFileError(f"{path}: no such file") from None
    except OSError as exc:  # a directory, a file that cannot be read
        raise RunFileError(f"{path}: cannot be read ({os_reason(exc)})") from None
    if len(data) > MOST_JSON_BYTES:
        raise RunFileError(f"{path}: larger than {MOST_JSON_BYTES >> 20} MiB, which no run's JSON file is")
    try:
        value = json.loads(data.decode())
    except UnicodeDecodeError:
        raise RunFileError(f"{path}: not a text file") from None
    except json.JSONDecodeError as exc:
        raise RunFileError(f"{path}: bad JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}") from None
    except RecursionError:
        raise RunFileError(f"{path}: nested deeper than {MOST_JSON_DEPTH} levels, which no run's file is") from None
    except ValueError as exc:  # an integer of more digits than Python converts
        raise RunFileError(f"{path}: {str(exc).split(';')[0]}, which no run's file holds") from None
    if not isinstance(value, dict):
        raise RunFileError(f"{path}: expected a JSON object, found {type(value).__name__}")
    problem = _json_problem(value)
    if problem:
        raise RunFileError(f"{path}: {problem}, which no run's file holds")
    return value


def _json_problem(value) -> str | None:
    """What no run writes in a JSON file: nesting deeper than MOST_JSON_DEPTH, a number that is not
    finite (NaN, Infinity, 1e400). Walked without recursion."""
    todo = [(value, 1)]
    while todo:
        item, depth = todo.pop()
        if isinstance(item, (dict, list)):
            if depth > MOST_JSON_DEPTH:
                return f"nested deeper than {MOST_JSON_DEPTH} levels"
            todo.extend((child, depth + 1) for child in (item.values() if isinstance(item, dict) else item))
        elif isinstance(item, float) and not math.isfinite(item):
            return f"a number {item}"
    return None


def _say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


class FailedWrites:
    """Says that a run file cannot be written (a full disk, a directory made read-only): once for each
    file and reason while it fails, and once when it is written again. What the learner writes on a
    timer goes through it and the run goes on, since the next period may find room::

        writes = FailedWrites(run_dir)
        writes.attempt("visited.npz", lambda: visited.save(path), then="training goes on; ...")
    """

    def __init__(self, run_dir: Path, say: Callable[[str], None] = _say):
        self.run_dir, self.say = Path(run_dir), say
        self.failing: dict[str, set[int | None]] = {}  # file name -> the errnos said

    def attempt(self, name: str, write: Callable[[], None], then: str) -> bool:
        """``write()`` the file ``name``; False, the failure said with ``then`` (what happens now), when it
        raises OSError."""
        try:
            write()
        except OSError as exc:
            self.failed(name, exc, then)
            return False
        self.written(name)
        return True

    def failed(self, name: str, exc: OSError, then: str) -> None:
        reasons = self.failing.setdefault(name, set())
        if exc.errno not in reasons:
            reasons.add(exc.errno)
            self.say(f"zenrl: cannot write {name} in {self.run_dir}: {os_reason(exc)}; {then}")

    def written(self, name: str) -> None:
        if self.failing.pop(name, None) is not None:
            self.say(f"zenrl: {name} in {self.run_dir} is written again")
