"""A bounded uniform sample of the observations actors visited during training (reservoir sampling),
kept in the run directory as visited.npz so figures can show where the policy was trained and where
it extrapolates."""
from __future__ import annotations

import io
import math
import os
import tokenize
import zipfile
from pathlib import Path

import numpy as np

from .run_files import RunFileError, atomic_write_bytes, check_regular_file

# What np.load and numpy's header reader raise on bytes that are no npz a run wrote: numpy tokenizes an
# array's header, so an unbalanced bracket or a quote in it is a tokenize.TokenError or a SyntaxError
NOT_AN_NPZ = (OSError, ValueError, EOFError, SyntaxError, tokenize.TokenError, zipfile.BadZipFile)


class VisitedStates:
    """Algorithm R over batches: after n observations offered, each is held with probability k/n."""

    def __init__(self, capacity: int, obs_dim: int, seed: int = 0):
        self.capacity = capacity
        self.sample = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.env_steps = np.zeros(capacity, dtype=np.int64)  # when each was visited
        self.seen = 0
        self.rng = np.random.default_rng(seed)

    def add(self, observations: np.ndarray, env_steps: int) -> None:
        """``observations``: (n, obs_dim) visited at around ``env_steps``."""
        n = len(observations)
        if n == 0 or self.capacity == 0:
            return
        positions = self.seen + np.arange(n)  # each observation's index in the whole stream
        fill = positions < self.capacity
        self.sample[positions[fill]] = observations[fill]
        self.env_steps[positions[fill]] = env_steps
        rest = np.flatnonzero(~fill)
        if len(rest):
            slots = (self.rng.random(len(rest)) * (positions[rest] + 1)).astype(np.int64)
            keep = slots < self.capacity
            slots, sources = slots[keep], rest[keep]
            # Two in one batch may draw the same slot; one at a time, the later would have replaced
            # the earlier, so keep the last of each.
            _, first_from_end = np.unique(slots[::-1], return_index=True)
            last = len(slots) - 1 - first_from_end
            self.sample[slots[last]] = observations[sources[last]]
            self.env_steps[slots[last]] = env_steps
        self.seen += n

    @property
    def size(self) -> int:
        return min(self.seen, self.capacity)

    def restore(self, saved: dict[str, np.ndarray]) -> None:
        """Continue from a saved sample (a resumed run)."""
        n = min(len(saved["observations"]), self.capacity)
        self.sample[:n], self.env_steps[:n] = saved["observations"][:n], saved["env_steps"][:n]
        self.seen = max(int(saved["seen"]), n)

    def save(self, path: Path) -> None:
        buffer = io.BytesIO()
        np.savez(buffer, observations=self.sample[:self.size], env_steps=self.env_steps[:self.size],
                 seen=np.int64(self.seen))
        atomic_write_bytes(Path(path), buffer.getvalue())


def load_visited(path: Path, obs_dim: int | None = None) -> dict[str, np.ndarray]:
    """visited.npz's observations, env_steps and seen; RunFileError naming the file unless they are what
    ``VisitedStates.save`` writes (observations of ``obs_dim`` numbers each, when given)."""
    _check_headers(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            saved = {name: data[name] for name in data.files}
    except FileNotFoundError:
        raise RunFileError(f"{path}: no such file") from None
    except NOT_AN_NPZ as exc:  # not an npz, cut short, pickled
        raise RunFileError(f"{path}: not a visited-states file ({str(exc)[:200] or type(exc).__name__})") from None
    obs, steps, seen = saved.get("observations"), saved.get("env_steps"), saved.get("seen")
    sound = (obs is not None and obs.ndim == 2 and obs.dtype == np.float32
             and (obs_dim is None or obs.shape[1] == obs_dim)
             and steps is not None and steps.shape == (len(obs),) and steps.dtype.kind in "iu"
             and seen is not None and seen.shape == () and seen.dtype.kind in "iu" and int(seen) >= len(obs))
    if not sound:
        shape = "" if obs_dim is None else f" of {obs_dim} numbers each"
        raise RunFileError(f"{path}: not the visited states a run writes (observations{shape}, their env_steps "
                           "and the count seen)")
    return saved


def _check_headers(path: Path) -> None:
    """RunFileError unless every array in the npz at ``path`` is stored as ``VisitedStates.save`` stores
    it (uncompressed, within the file's own size) and holds exactly its stored bytes, as the array's
    own header says: read before any array is loaded, so a header that claims a huge shape costs nothing."""
    check_regular_file(path)
    try:
        stored = os.path.getsize(path)
        with zipfile.ZipFile(path) as archive:
            for info in archive.infolist():
                with archive.open(info) as member:
                    version = np.lib.format.read_magic(member)
                    read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                                   else np.lib.format.read_array_header_2_0)
                    shape, _, dtype = read_header(member)
                    header_bytes = member.tell()
                data_bytes = math.prod(shape) * dtype.itemsize
                if (info.compress_type != zipfile.ZIP_STORED or header_bytes + data_bytes != info.file_size
                        or info.compress_size != info.file_size or info.file_size > stored):
                    raise RunFileError(f"{path}: {info.filename} claims a {'x'.join(map(str, shape)) or 'scalar'} "
                                       f"{dtype} array in {info.file_size} stored bytes, which is not how a run "
                                       "saves its visited states")
    except RunFileError:
        raise
    except FileNotFoundError:
        raise RunFileError(f"{path}: no such file") from None
    except NOT_AN_NPZ as exc:  # not an npz, cut short, a bad header
        raise RunFileError(f"{path}: not a visited-states file ({str(exc)[:200] or type(exc).__name__})") from None
