"""The runs of a grid (``zenrl compare``, ``zenrl sweep``, ``zenrl.compare``, ``zenrl.sweep``), each as its
own ``python -m zenrl train`` child process, at most ``jobs`` at a time.

    with GridRuns(jobs) as runs:
        futures = {runs.submit(cfg): key for key, cfg in todo}      # each future: the run's summary
        for future in finished_with_progress(futures, len(todo)):
            summary = future.result()                                 # GridRunFailed: that run's one line

A fresh interpreter imports only zenrl. It never re-imports the caller's ``__main__``, as
multiprocessing's spawn does (a script without an ``if __name__ == "__main__"`` guard would start the
grid again in every worker, and a notebook has no ``__main__`` file to import), and a run that crashes
ends only its own process. Each child has a session of its own, so a terminal's Ctrl-C reaches only the
grid, which passes one SIGINT to each running child: each writes its checkpoint and summary. A child
whose grid is killed (even with SIGKILL) gets SIGINT from the kernel and stops the same way.
"""
from __future__ import annotations

import ctypes
import json
import signal
import subprocess
import sys
import tempfile
import threading
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

from zenrl.algos import TrainConfig
from zenrl.learner.run_files import RunFileError

from .errors import TrainingError
from .grid_files import read_summary
from .spawn import child_environment

STOP_WAIT_S = 120.0  # for a stopped child's final checkpoint, evaluation and summary
PR_SET_PDEATHSIG = 1


class GridRunFailed(TrainingError):
    """A run of the grid whose child exited without its summary; the message is its one line."""


def _stop_with_parent() -> None:
    """In the child, before it starts: SIGINT when the grid's process dies (Linux; elsewhere a child
    outlives a killed grid). The kernel sends it when the thread that started the child ends, and
    that thread waits for the child to exit before it takes another run."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGINT)
    except (OSError, AttributeError):
        pass


def train_argv(settings_file: Path, cfg: TrainConfig) -> list[str]:
    """``zenrl train`` of ``cfg``: its settings from ``settings_file``, and what ``--config`` leaves out
    (the run directory and id) as flags. ``--overwrite``: a run without summary.json starts again."""
    # -P (Python 3.11 on): the working directory is not put first on the child's import path, so a
    # student's own msgpack.py or gym.py there cannot break or hijack the run
    safe_path = ["-P"] if sys.version_info >= (3, 11) else []
    argv = [sys.executable, *safe_path, "-m", "zenrl", "train", "--config", str(settings_file), "--algo", cfg.algo,
            "--mode", cfg.mode, "--run-dir", str(cfg.run_dir), "--overwrite"]
    return argv + (["--run-id", cfg.run_id] if cfg.run_id else [])


class GridRuns:
    """A thread per running child (it only waits on the process), ``jobs`` of them at once."""

    def __init__(self, jobs: int):
        self.pool = ThreadPoolExecutor(max_workers=jobs, thread_name_prefix="zenrl-grid-run")
        self.settings_dir = tempfile.TemporaryDirectory(prefix="zenrl-grid-")
        self.children: set[subprocess.Popen] = set()
        self.lock = threading.Lock()
        self.stopping = False
        self.submitted = 0

    def __enter__(self) -> GridRuns:
        return self

    def __exit__(self, kind, _exc, _tb) -> None:
        if kind is not None:  # Ctrl-C, or an error: no run starts any more, the running ones stop cleanly
            self.stop()
        self.pool.shutdown(wait=True, cancel_futures=True)
        self.settings_dir.cleanup()

    def submit(self, cfg: TrainConfig) -> Future:
        self.submitted += 1
        path = Path(self.settings_dir.name) / f"run{self.submitted}.json"
        path.write_text(json.dumps(cfg.to_dict()))
        return self.pool.submit(self._run, cfg, path)

    def _run(self, cfg: TrainConfig, settings_file: Path) -> dict:
        with self.lock:
            if self.stopping:
                raise GridRunFailed(f"{cfg.run_dir}: not started, the grid is stopping")
            child = subprocess.Popen(train_argv(settings_file, cfg), stdin=subprocess.DEVNULL,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=child_environment(),
                                     start_new_session=True, preexec_fn=_stop_with_parent)
            self.children.add(child)
        try:
            _, err = child.communicate()
        finally:
            with self.lock:
                self.children.discard(child)
        said = err.decode(errors="replace").strip()
        summary_path = Path(cfg.run_dir) / "summary.json"
        if child.returncode != 0 or not summary_path.is_file():
            lines = said.splitlines()
            if len(lines) > 1:  # what the run said before its last line, which its last line may point to
                print("\n".join(lines[:-1]), file=sys.stderr, flush=True)
            last = lines[-1] if lines else f"exit code {child.returncode}, nothing said"
            raise GridRunFailed(f"{cfg.run_dir}: {last}")
        if said:  # a finished run's warnings
            print(said, file=sys.stderr, flush=True)
        try:
            summary = read_summary(summary_path, cfg.seed)
        except RunFileError as exc:
            raise GridRunFailed(str(exc)) from None
        if summary is None:
            raise GridRunFailed(f"{summary_path}: the run was stopped before its end")
        return summary

    def stop(self) -> None:
        """One SIGINT to each running child, then wait (up to STOP_WAIT_S) for its final save."""
        with self.lock:
            self.stopping = True
            children = list(self.children)
        for child in children:
            try:
                child.send_signal(signal.SIGINT)
            except ProcessLookupError:
                pass
        for child in children:
            try:
                child.wait(timeout=STOP_WAIT_S)
            except subprocess.TimeoutExpired:
                print(f"zenrl: a run (pid {child.pid}) did not stop within {STOP_WAIT_S:.0f} s: killed",
                      file=sys.stderr, flush=True)
                child.kill()
