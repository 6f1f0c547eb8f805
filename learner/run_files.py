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

    def __init__(self, path: Path, metric_names: tuple[str, ...], flush_every_s: float = 2.0):
        self.columns = self.BASE_COLUMNS + tuple(n for n in metric_names if n not in self.BASE_COLUMNS)
        self.file = open(path, "w", newline="")
        self.writer = csv.DictWriter(self.file, fieldnames=self.columns, extrasaction="raise")
        self.writer.writeheader()
        self.flush_every_s = flush_every_s
        self._last_flush = time.monotonic()

    def write(self, row: dict) -> None:
        self.writer.writerow(row)
        if time.monotonic() - self._last_flush > self.flush_every_s:
            self.flush()

    def flush(self) -> None:
        self.file.flush()
        self._last_flush = time.monotonic()

    def close(self) -> None:
        if not self.file.closed:
            self.file.flush()
            self.file.close()
