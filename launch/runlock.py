"""The lock of a run directory (``RunLock``): an flock on RUN_DIR/.lock, which names the holder's pid.
The process that runs the run holds it until the run ends (its learner, in processes mode, shares it:
handover.py), and the kernel lets go of it when the last holder dies, however it dies. Only a run takes
it: reading a run (plot, watch, eval, ``zenrl.Run``) needs none. A .lock that is not a regular file is
refused, never written through.
"""
from __future__ import annotations

import errno
import os
import socket
import stat
import sys
import time
from pathlib import Path

from .errors import TrainingError

try:
    import fcntl
except ImportError:  # Windows: no flock
    fcntl = None

LOCK_FILE = ".lock"  # RunLock's; left behind (unlocked) only by a process that was killed


class RunLock:
    """A run directory claimed by this process: an exclusive flock on RUN_DIR/.lock, which holds this
    process's pid and host for whoever is refused. The kernel drops the lock when the process ends,
    however it ends (a stale .lock is taken over by the next run)::

        lock = RunLock()
        if not lock.try_acquire(run_dir):   # makes the directory if need be
            print(held_by(run_dir))         # "pid 1234"
        ...                                 # the run
        lock.release()                      # removes .lock (``undo=True``: and the directories it made)

    Without fcntl (Windows), or on a file system without locks, there is no lock: ``try_acquire``
    says so on stderr and succeeds."""

    def __init__(self):
        self.path: Path | None = None
        self.fd: int | None = None
        self.made: list[Path] = []  # the directories try_acquire made, deepest first

    def try_acquire(self, run_dir: Path, wait_s: float = 0.0) -> bool:
        """Lock ``run_dir``, trying for up to ``wait_s`` seconds; False if another process holds it."""
        if self.fd is not None:
            raise RuntimeError(f"{self.path} is held already")
        run_dir = Path(run_dir)
        self.made = [p for p in (run_dir, *run_dir.parents) if not p.exists()]
        run_dir.mkdir(parents=True, exist_ok=True)
        if fcntl is None:
            _not_locked(run_dir, "this platform has no fcntl file locks")
            return True
        path = run_dir / LOCK_FILE
        deadline = time.monotonic() + wait_s
        while True:
            fd = open_lock_file(path)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                if time.monotonic() >= deadline:
                    return False
                time.sleep(0.05)
                continue
            except OSError as exc:
                if exc.errno not in (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS):
                    os.close(fd)
                    raise
                empty = os.fstat(fd).st_size == 0  # a .lock no run wrote, made just now
                os.close(fd)
                if empty:
                    path.unlink(missing_ok=True)
                _not_locked(run_dir, f"its file system has no file locks ({exc.strerror})")
                return True
            # A holder removes .lock as it lets go: a file opened just before that is one nobody else
            # will lock again, so this lock counts only if the path still names the file locked.
            if _same_file(fd, path):
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.write(fd, _holder_line())
        self.fd, self.path = fd, path
        return True

    @classmethod
    def adopt(cls, fd: int, path: Path) -> RunLock:
        """The lock another process holds on ``path`` (RUN_DIR/.lock) through ``fd``, a descriptor of the same
        open file passed to this one (handover.py): both hold it now, and it lasts while either lives."""
        if not _same_file(fd, Path(path)):
            os.close(fd)
            raise RuntimeError(f"the descriptor passed is not {path}'s")
        lock = cls()
        lock.fd, lock.path = fd, Path(path)
        return lock

    def name_holder(self) -> None:
        """Write this process's pid and host into .lock, for whoever is refused: the process that shared the
        lock with it (handover.py) is gone, and this one holds it alone. A directory that cannot take the
        write (a full disk) keeps the old name: the lock itself holds either way."""
        try:
            os.ftruncate(self.fd, 0)
            os.pwrite(self.fd, _holder_line(), 0)
        except OSError:
            pass

    def release(self, undo: bool = False) -> None:
        """Let go, removing .lock first (while still held, so that no other process holds a lock on a
        file about to go). ``undo``: also remove the directories try_acquire made, if still empty."""
        if self.fd is not None:
            try:
                if _same_file(self.fd, self.path):
                    self.path.unlink()
            except OSError:  # a directory gone read-only keeps its .lock: harmless, the lock itself goes below
                pass
            finally:
                os.close(self.fd)
                self.fd = None
        if undo:
            for made in self.made:
                try:
                    made.rmdir()
                except OSError:
                    break
        self.made = []

    def __enter__(self) -> RunLock:
        return self

    def __exit__(self, *_exc) -> None:
        self.release()


# Never through a link, never blocking (a FIFO planted as .lock would block an open for writing)
NOFOLLOW_NONBLOCK = getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0)
LOCK_OPEN_FLAGS = os.O_RDWR | os.O_CREAT | NOFOLLOW_NONBLOCK


def open_lock_file(path: Path) -> int:
    """RUN_DIR/.lock opened for the lock, made if need be. A .lock that is not a regular file of its own (a
    symlink or a hard link, which would have the lock's pid written into a file elsewhere, a directory, a
    FIFO) is refused in one line (TrainingError), before anything is written."""
    try:
        fd = os.open(path, LOCK_OPEN_FLAGS, 0o666)
    except OSError as exc:
        if exc.errno not in (errno.ELOOP, errno.EISDIR, errno.ENXIO, errno.EMLINK):
            raise
        fd = None
    if fd is not None:
        info = os.fstat(fd)
        if stat.S_ISREG(info.st_mode) and info.st_nlink == 1:
            return fd
        os.close(fd)
        if stat.S_ISREG(info.st_mode):  # a hard link: the same file under another name, maybe outside the run
            raise TrainingError(f"{path} has {info.st_nlink - 1} other hard link(s), so it is not the run's own "
                                "lock file: remove it (zenrl writes nothing into it)")
    raise TrainingError(f"{path} is {_file_kind(path)}, not the regular file a run's lock is: remove it "
                        "(zenrl writes nothing through it)")


def _file_kind(path: Path) -> str:
    try:
        mode = os.lstat(path).st_mode
    except OSError:
        return "not a regular file"
    return ("a symbolic link" if stat.S_ISLNK(mode) else "a directory" if stat.S_ISDIR(mode)
            else "a FIFO" if stat.S_ISFIFO(mode) else "a device or socket")


def _holder_line() -> bytes:
    return f"{os.getpid()}\n{socket.gethostname()}\n".encode()


def _not_locked(run_dir: Path, why: str) -> None:
    print(f"zenrl: warning: {why}, so {run_dir} is not locked: start no other run in it while this one runs",
          file=sys.stderr)


def _same_file(fd: int, path: Path) -> bool:
    try:
        return os.path.samestat(os.fstat(fd), os.stat(path))
    except FileNotFoundError:
        return False


def in_use_error(flag: str, run_dir: Path) -> TrainingError:
    holder = held_by(run_dir)
    pid = holder.split()[1] if holder.startswith("pid ") else ""
    return TrainingError(f"{flag} {run_dir}: in use by {holder}, whose run is still going: wait for it to end, "
                         f"or stop it first{f' (kill {pid})' if pid else ''}")


def is_locked(run_dir: Path) -> bool:
    """Whether a process holds ``run_dir``'s lock now; it creates nothing (a resume asks this before it
    reads the run's files, whose state a running run is changing)."""
    if fcntl is None:
        return False
    try:
        fd = os.open(Path(run_dir) / LOCK_FILE, os.O_RDONLY | NOFOLLOW_NONBLOCK)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        fcntl.flock(fd, fcntl.LOCK_UN)
        return False
    except BlockingIOError:
        return True
    except OSError:  # a file system without locks
        return False
    finally:
        os.close(fd)


def held_by(run_dir: Path) -> str:
    """Who holds ``run_dir``'s lock, as its .lock says: "pid 1234", with " on host h" when that is
    another machine (a shared file system), or "another process" if it does not say."""
    deadline = time.monotonic() + 1.0  # a holder writes its pid just after it has the lock
    while True:
        try:
            lines = (Path(run_dir) / LOCK_FILE).read_text(errors="replace").split()
        except OSError:
            lines = []
        if lines or time.monotonic() >= deadline:
            break
        time.sleep(0.05)
    if not lines or not lines[0].isdigit():
        return "another process"
    host = lines[1] if len(lines) > 1 else ""
    return f"pid {lines[0]}" + (f" on host {host}" if host and host != socket.gethostname() else "")
