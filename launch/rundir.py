"""A run's settings and directory, checked before anything starts: ``prepare`` validates the config
(including what its actors would refuse, the env id, the Zenoh config file and the endpoint) and fills
in the run id and directory (``check_config``), all before it touches a file; then it claims the
directory (``claim_run_dir``): it locks it, refuses one that another process is using or that holds a
run or other files, and only then writes config.json. The endpoint and directory checks serve the
other commands too (watch, record, plot).

The lock itself (``RunLock``, an flock on RUN_DIR/.lock) is runlock.py's.
"""
from __future__ import annotations

import errno
import json
import os
import secrets
import socket
import time
from pathlib import Path

import zenoh

from zenrl.actors.envs import env_info
from zenrl.algos import ConfigError, TrainConfig, get_algorithm
from zenrl.algos.config import actor_limits
from zenrl.learner.run_files import BEST, CHECKPOINT, VISITED, RunFileError, check_regular_file, write_json
from zenrl.protocol import ProtocolError, check_run_id
from zenrl.protocol.codec import check_run_config_sizes
from zenrl.protocol.session import endpoint_parts

from .errors import TrainingError
from .runlock import LOCK_FILE, RunLock, in_use_error

# What zenrl plot writes in RUN_DIR/figures (cli/figures.py): its list of the figures, and their names
PLOT_INDEX = "figures.json"
FIGURE_FILES = ("learning_curve.png", "training_curves.png", "maps.png", "maps_velocity_grid.png",
                "visited_states.png")
RUN_FILES = ("config.json", "metrics.csv", CHECKPOINT, BEST, "summary.json", VISITED, "endpoint.txt")


def prepare(cfg: TrainConfig, resume: bool = False, overwrite: bool = False,
            lock: RunLock | None = None) -> TrainConfig:
    """Validate everything and fill in the run id and directory, before any process starts and before
    any file is touched, then claim the directory (``claim_run_dir``): with ``lock``, held by the
    caller until its run ends; without one, only while the directory is checked and config.json written.
    A directory that holds a run is refused unless this is its ``resume``, or ``overwrite`` says to
    replace it; one that another process uses is refused either way."""
    check_config(cfg)
    claim_run_dir(cfg, resume, overwrite, lock)
    return cfg


def check_config(cfg: TrainConfig) -> TrainConfig:
    """Validate everything a run is given and fill in its run id and directory, touching no file."""
    cfg.validate()
    get_algorithm(cfg.algo)
    try:  # a config its actors would refuse (they check what a stranger could send them) never starts
        check_run_config_sizes(cfg.to_dict(), actor_limits())
    except ProtocolError as exc:
        raise ConfigError(f"{exc}: more than an actor accepts") from None
    env_info(cfg.env_id, cfg.env_kwargs_dict)  # raises for an unknown or unsupported env id
    check_zenoh_config(cfg.zenoh_config)
    check_endpoint("--listen", cfg.listen)
    if cfg.mode == "processes":
        check_listen_free(cfg.listen)
    if not cfg.run_id:
        cfg.run_id = f"{cfg.algo}-{secrets.token_hex(4)}"
    check_run_id(cfg.run_id)
    if not cfg.run_dir:
        stamp = time.strftime('%Y%m%d-%H%M%S')
        cfg.run_dir = str(Path("runs") / f"{cfg.algo}-seed{cfg.seed}-{stamp}-{cfg.run_id[-8:]}")
    check_run_dir(Path(cfg.run_dir))
    return cfg


def claim_run_dir(cfg: TrainConfig, resume: bool = False, overwrite: bool = False,
                  lock: RunLock | None = None) -> None:
    """Lock ``cfg.run_dir`` and check it, then write config.json. The lock comes first, so two runs
    started together cannot both pass the checks, and --overwrite deletes nothing another process is
    using. ``lock`` stays held on success (the caller releases it when the run ends); without one, the
    directory is locked only until this returns. A refusal leaves the directory as it was."""
    run_dir = Path(cfg.run_dir)
    flag = "--resume" if resume else "--run-dir"
    held = lock if lock is not None else RunLock()
    try:
        try:
            if not held.try_acquire(run_dir):
                raise in_use_error(flag, run_dir)
            _check_and_write(cfg, run_dir, resume, overwrite)
        except OSError as exc:
            raise TrainingError(f"{flag} {run_dir}: {exc.strerror or exc}") from None
    except BaseException:
        held.release(undo=True)
        raise
    if lock is None:
        held.release()


def _check_and_write(cfg: TrainConfig, run_dir: Path, resume: bool, overwrite: bool) -> None:
    # A run file is a file, or a link to one (which --overwrite unlinks, never its target); a folder or a
    # FIFO under its name is not. A dangling link under a run file's name holds nothing: the run's atomic
    # writes replace it, so it is neither a run nor another file.
    existing = [name for name in RUN_FILES if (run_dir / name).is_file()]
    dangling = [name for name in RUN_FILES if (run_dir / name).is_symlink() and not (run_dir / name).exists()]
    others = sorted(p.name for p in run_dir.iterdir()
                    if p.name not in (*existing, *dangling, "figures", LOCK_FILE)) if run_dir.is_dir() else []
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
        plotted = plotted_files(run_dir)  # refused here, before any file is deleted, if it holds a user's file
        for path in [*(run_dir / name for name in existing), *plotted]:
            path.unlink()
        figures = run_dir / "figures"
        if figures.is_symlink():
            figures.unlink()  # the link only, never what it points to
        elif plotted:
            figures.rmdir()  # empty now: it held zenrl plot's files only
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        write_json(run_dir / "config.json", cfg.to_dict())
    except OSError as exc:
        raise TrainingError(f"--run-dir {run_dir}: {exc.strerror or exc}") from None


def plotted_files(run_dir: Path) -> list[Path]:
    """What ``zenrl plot`` wrote in RUN_DIR/figures, which --overwrite deletes with the run: figures.json,
    the figures it lists (by the names plot gives them) and their temporary files. TrainingError naming
    the others, if it holds any (a user's notes, a folder): --overwrite deletes nothing of theirs."""
    figures = run_dir / "figures"
    if figures.is_symlink() or not figures.exists():
        return []  # a link is unlinked, never followed
    if not figures.is_dir():
        raise TrainingError(f"--run-dir {run_dir}: {figures} is a file zenrl plot did not write: move it out of "
                            "the run, then --overwrite replaces the run")
    ours = {PLOT_INDEX} | (_listed_figures(figures / PLOT_INDEX) & set(FIGURE_FILES))
    entries = sorted(figures.iterdir())
    others = [p.name for p in entries if p.is_dir() and not p.is_symlink() or not _plotted_name(p.name, ours)]
    if others:
        raise TrainingError(f"--run-dir {run_dir}: {figures} holds files zenrl plot did not write "
                            f"({', '.join(others[:3])}{', ...' if len(others) > 3 else ''}): move them out of the "
                            "run, then --overwrite replaces the run")
    return entries


def _plotted_name(name: str, ours: set[str]) -> bool:
    """A file of ``ours``, or the temporary file of one (``.NAME.XXXX.tmp``, atomic_write_bytes's)."""
    return name in ours or any(name.startswith(f".{own}.") and name.endswith(".tmp") for own in ours)


def _listed_figures(index: Path) -> set[str]:
    """The file names figures.json lists; none for one that is not plot's list of paths."""
    try:
        check_regular_file(index)
        with open(index, "rb") as f:
            listed = json.loads(f.read(1 << 16))
    except (OSError, ValueError, RunFileError):  # missing, unreadable, not JSON
        return set()
    return {Path(p).name for p in listed if isinstance(p, str)} if isinstance(listed, list) else set()


def check_run_dir(run_dir: Path, flag: str = "--run-dir") -> None:
    """A directory that can be made and written to: not a file, not under /proc, /sys or /dev. ``flag``
    names the setting it came from in the error."""
    if not str(run_dir).strip() or str(run_dir) != str(run_dir).strip():
        raise TrainingError(f"{flag} {str(run_dir)!r}: a directory name that begins or ends with a space, or is "
                            "blank, is one no command line names by mistake: give another")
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
    protocol, _, port = endpoint_parts(endpoint)
    # Port 0 would be a port the system picks, which no actor could be told
    if protocol in ("tcp", "udp", "tls", "quic") and not (port.isdigit() and 1 <= int(port) <= 65535):
        raise TrainingError(f"{flag} {endpoint}: the port must be a number from 1 to 65535"
                            f"{' (leave --listen out for a free one)' if flag == '--listen' else ''}")


def check_listen_free(endpoint: str) -> None:
    """A --listen TCP endpoint this machine has and no other process listens on (the learner's own bind,
    later, is what claims it)."""
    protocol, host, port = endpoint_parts(endpoint)
    if protocol != "tcp" or not port.isdigit():
        return
    try:
        free = port_free(host, int(port))
    except OSError as exc:  # not an address of this machine, or a name that does not resolve
        raise TrainingError(f"--listen {endpoint}: cannot listen there ({exc.strerror or exc})") from None
    if not free:
        raise TrainingError(f"--listen {endpoint}: another process listens on port {port}; give another port, "
                            "or leave --listen out for a free one")


def port_free(host: str, port: int) -> bool:
    """Whether a listener could take the port now. SO_REUSEADDR, as Zenoh's own listener sets it: a port
    whose last connections sit in TIME_WAIT (for a minute after a run) is free to listen on. Raises
    OSError for a host that is not this machine's."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
            return True
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                return False
            raise


def check_zenoh_config(path: str) -> None:
    """A --zenoh-config file that Zenoh accepts: it exists, is JSON5, and names only keys Zenoh knows."""
    if not path:
        return
    try:
        zenoh.Config.from_file(str(path))
    except Exception as exc:  # zenoh raises ZError for all of these
        reason = " ".join(str(exc).split()).split(" at /")[0]  # drop the Rust source location
        raise TrainingError(f"--zenoh-config {path}: {reason[:300]}") from None
