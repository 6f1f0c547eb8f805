"""The run directory's files, written so that a crash never leaves a half-written one behind."""
from __future__ import annotations

import csv
import io
import json
import os
import tempfile
import time
from pathlib import Path

import torch


class RunFileError(ValueError):
    """A run file that cannot be used; the message names the file and what is wrong with it."""


def _file_mode() -> int:
    """What open() would give a new file under this process's umask (mkstemp gives 0600)."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write to a temporary file in the same directory, fsync, rename over ``path``, fsync the directory
    (so the rename itself survives a power cut). The file gets the umask's usual mode, so a teammate
    on a shared machine can read the run."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, _file_mode())
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    directory = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(directory)
    finally:
        os.close(directory)


def write_json(path: Path, obj) -> None:
    atomic_write_bytes(path, (json.dumps(obj, indent=2, sort_keys=True) + "\n").encode())


def save_checkpoint(path: Path, state: dict) -> None:
    """``state`` holds only tensors, numbers, strings and containers, so it loads with weights_only=True."""
    buffer = io.BytesIO()
    torch.save(state, buffer)
    atomic_write_bytes(path, buffer.getvalue())


def load_checkpoint(path: Path) -> dict:
    """A checkpoint's state; RunFileError for a file that is missing, cut short, not a checkpoint, or
    holds anything but tensors, numbers, strings and containers (weights_only: no pickled objects)."""
    path = Path(path)
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise RunFileError(f"{path}: no such checkpoint") from None
    except Exception as exc:  # torch raises whatever its unpickler or zip reader met
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise RunFileError(f"{path}: not a readable zenrl checkpoint ({reason[:200]})") from None
    if not isinstance(state, dict) or not {"config", "policy", "learner", "counters"} <= set(state):
        raise RunFileError(f"{path}: not a zenrl checkpoint (it lacks config, policy, learner or counters)")
    return state


def read_json(path: Path) -> dict:
    """A JSON object from a run file; RunFileError naming the file, and the line for bad JSON."""
    path = Path(path)
    try:
        value = json.loads(path.read_text())
    except FileNotFoundError:
        raise RunFileError(f"{path}: no such file") from None
    except UnicodeDecodeError:
        raise RunFileError(f"{path}: not a text file") from None
    except json.JSONDecodeError as exc:
        raise RunFileError(f"{path}: bad JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}") from None
    if not isinstance(value, dict):
        raise RunFileError(f"{path}: expected a JSON object, found {type(value).__name__}")
    return value


def check_metrics(path: Path, columns: tuple[str, ...]) -> None:
    """metrics.csv has this run's header and only rows whose counters are numbers (a crash may cut the
    last line short, which is allowed); RunFileError naming the line otherwise."""
    path = Path(path)
    if not path.exists():
        return
    with open(path, newline="") as f:
        reader = csv.reader(f)
        header = tuple(next(reader, ()))
        if header != tuple(columns):
            raise RunFileError(f"{path}: its columns are not the ones this run logs; is it another algorithm's?")
        rows = list(reader)
    for number, row in enumerate(rows, start=2):
        if len(row) != len(columns):
            if number == len(rows) + 1:
                continue  # a last line cut short by a crash: dropped on resume
            raise RunFileError(f"{path}, line {number}: {len(row)} fields, the header has {len(columns)}")
        for name, value in zip(columns, row):
            if (name == "env_steps" and not value.isdigit()) or (name == "wall_s" and not _is_number(value)):
                raise RunFileError(f"{path}, line {number}: {name} is {value[:20]!r}, not a number")


def _is_number(text: str) -> bool:
    try:
        float(text)
        return True
    except ValueError:
        return False


class MetricsLog:
    """metrics.csv: one row per finished episode (kind=episode), per update (kind=update) and per
    greedy evaluation during training (kind=eval, with --eval-every).

    Rows are appended and flushed at most every ``flush_every_s`` seconds, so a
    crash loses at most that much; the header is fixed at start so pandas reads
    the file at any moment.
    """

    BASE_COLUMNS = ("kind", "wall_s", "env_steps", "updates", "weights_version", "episode_return",
                    "episode_length", "eval_mean", "eval_std")

    def __init__(self, path: Path, metric_names: tuple[str, ...], flush_every_s: float = 2.0,
                 keep_until_env_steps: int | None = None):
        """``keep_until_env_steps`` (on resume): keep the rows of an existing file up to that env step,
        the checkpoint's, and append after them; rows logged after the checkpoint are history that the
        resumed run will redo."""
        self.columns = self.BASE_COLUMNS + tuple(n for n in metric_names if n not in self.BASE_COLUMNS)
        text = io.StringIO()
        header = csv.DictWriter(text, fieldnames=self.columns, extrasaction="raise")
        header.writeheader()
        if keep_until_env_steps is not None:
            header.writerows(self._rows_until(Path(path), keep_until_env_steps))
        atomic_write_bytes(Path(path), text.getvalue().encode())
        self.file = open(path, "a", newline="")
        self.writer = csv.DictWriter(self.file, fieldnames=self.columns, extrasaction="raise")
        self.flush_every_s = flush_every_s
        self._last_flush = time.monotonic()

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
        self.writer.writerow(row)
        if time.monotonic() - self._last_flush > self.flush_every_s:
            self.flush()

    def flush(self) -> None:
        if not self.file.closed:  # close() has flushed already
            self.file.flush()
        self._last_flush = time.monotonic()

    def close(self) -> None:
        if not self.file.closed:
            self.file.flush()
            self.file.close()
