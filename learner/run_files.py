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


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write to a temporary file in the same directory, fsync, then rename over ``path``."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_json(path: Path, obj) -> None:
    atomic_write_bytes(path, (json.dumps(obj, indent=2, sort_keys=True) + "\n").encode())


def save_checkpoint(path: Path, state: dict) -> None:
    """``state`` holds only tensors, numbers, strings and containers, so it loads with weights_only=True."""
    buffer = io.BytesIO()
    torch.save(state, buffer)
    atomic_write_bytes(path, buffer.getvalue())


def load_checkpoint(path: Path) -> dict:
    return torch.load(path, map_location="cpu", weights_only=True)


class MetricsLog:
    """metrics.csv: one row per finished episode (kind=episode) and per update (kind=update).

    Rows are appended and flushed at most every ``flush_every_s`` seconds, so a
    crash loses at most that much; the header is fixed at start so pandas reads
    the file at any moment.
    """

    BASE_COLUMNS = ("kind", "wall_s", "env_steps", "updates", "weights_version", "episode_return",
                    "episode_length")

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
