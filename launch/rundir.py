"""A run's settings and directory, checked before anything starts: ``prepare`` validates the config
(including what its actors would refuse, the env id, the Zenoh config file and the endpoint), fills in
the run id and directory, and refuses a directory that holds a run or other files, all before it
touches a file; only then does it write config.json. The endpoint and directory checks serve the
other commands too (watch, record, plot).
"""
from __future__ import annotations

import json
import os
import secrets
import shutil
import time
from pathlib import Path

import zenoh

from zenrl.actors.envs import env_info
from zenrl.algos import ConfigError, TrainConfig, get_algorithm
from zenrl.algos.config import actor_limits
from zenrl.learner.checkpoints import CHECKPOINT, VISITED
from zenrl.learner.run_files import write_json
from zenrl.protocol import ProtocolError, check_run_id
from zenrl.protocol.codec import check_run_config_sizes

from .errors import TrainingError

RUN_FILES = ("config.json", "metrics.csv", CHECKPOINT, "summary.json", VISITED, "endpoint.txt")


def prepare(cfg: TrainConfig, resume: bool = False, overwrite: bool = False) -> TrainConfig:
    """Validate everything and fill in the run id and directory, before any process starts and before
    any file is touched. A directory that holds a run is refused unless this is its ``resume``, or
    ``overwrite`` says to replace it."""
    cfg.validate()
    get_algorithm(cfg.algo)
    try:  # a config its actors would refuse (they check what a stranger could send them) never starts
        check_run_config_sizes(cfg.to_dict(), actor_limits())
    except ProtocolError as exc:
        raise ConfigError(f"{exc}: more than an actor accepts") from None
    env_info(cfg.env_id)  # raises for an unknown or unsupported env id
    check_zenoh_config(cfg.zenoh_config)
    check_endpoint("--listen", cfg.listen)
    if not cfg.run_id:
        cfg.run_id = f"{cfg.algo}-{secrets.token_hex(4)}"
    check_run_id(cfg.run_id)
    if not cfg.run_dir:
        stamp = time.strftime('%Y%m%d-%H%M%S')
        cfg.run_dir = str(Path("runs") / f"{cfg.algo}-seed{cfg.seed}-{stamp}-{cfg.run_id[-8:]}")
    run_dir = Path(cfg.run_dir)
    check_run_dir(run_dir)
    existing = [name for name in RUN_FILES if (run_dir / name).exists()]
    others = sorted(p.name for p in run_dir.iterdir() if p.name not in (*RUN_FILES, "figures")) \
        if run_dir.is_dir() else []
    if others and not resume:
        # Not a run's directory (it could be / or a home directory): run files go in a directory of their own
        raise TrainingError(f"--run-dir {run_dir} holds other files ({', '.join(others[:3])}"
                            f"{', ...' if len(others) > 3 else ''}): give a new or empty directory")
    if existing and not resume:
        if not overwrite:
            advice = (f"continue it with zenrl train --resume {run_dir}, or replace it with --overwrite"
                      if (run_dir / CHECKPOINT).exists() else "it has no checkpoint to resume; replace it with "
                      "--overwrite")
            raise TrainingError(f"--run-dir {run_dir} holds a run already ({', '.join(existing)}): {advice}")
        for name in existing:
            (run_dir / name).unlink()
        shutil.rmtree(run_dir / "figures", ignore_errors=True)  # zenrl plot's, of the run replaced
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        write_json(run_dir / "config.json", cfg.to_dict())
    except OSError as exc:
        raise TrainingError(f"--run-dir {run_dir}: {exc.strerror or exc}") from None
    return cfg


def check_run_dir(run_dir: Path, flag: str = "--run-dir") -> None:
    """A directory that can be made and written to: not a file, not under /proc, /sys or /dev. ``flag``
    names the setting it came from in the error."""
    resolved = Path(os.path.abspath(run_dir))
    for system in ("/proc", "/sys", "/dev"):
        if resolved.is_relative_to(system) and not resolved.is_relative_to("/dev/shm"):
            raise TrainingError(f"{flag} {run_dir}: under {system}, which holds the kernel's files, not yours")
    for parent in (resolved, *resolved.parents):
        if parent.exists():
            if not parent.is_dir():
                raise TrainingError(f"{flag} {run_dir}: {parent} is a file, not a directory")
            if not os.access(parent, os.W_OK | os.X_OK):
                raise TrainingError(f"{flag} {run_dir}: {parent} is not writable")
            break


def check_endpoint(flag: str, endpoint: str) -> None:
    """An endpoint Zenoh can use, <protocol>/<address> (tcp/127.0.0.1:7447), checked before anything starts."""
    if not endpoint:
        return
    try:
        zenoh.Config().insert_json5("connect/endpoints", json.dumps([endpoint]))
    except Exception:  # zenoh's Json5Err
        raise TrainingError(f"{flag} {endpoint!r}: an endpoint is <protocol>/<address>, e.g. tcp/127.0.0.1:7447") \
            from None


def check_zenoh_config(path: str) -> None:
    """A --zenoh-config file that Zenoh accepts: it exists, is JSON5, and names only keys Zenoh knows."""
    if not path:
        return
    try:
        zenoh.Config.from_file(str(path))
    except Exception as exc:  # zenoh raises ZError for all of these
        reason = " ".join(str(exc).split()).split(" at /")[0]  # drop the Rust source location
        raise TrainingError(f"--zenoh-config {path}: {reason[:300]}") from None
