"""The run's checkpoint as the learner keeps it on disk: metrics.csv's waiting rows, checkpoint.pt and
visited.npz, written together, and what a write that fails means for the run.

    checkpoints = CheckpointWriter(cfg, run_dir, updater, stats, visited, log, writes, clock)
    if checkpoints.due(now):
        checkpoints.save()              # the --checkpoint-every timer's: a failure is said, tried again next time
    failed = checkpoints.write(log.close())   # the run's end: {file: error} of those not written

checkpoint.pt is written only once metrics.csv holds every row up to it, since a resume keeps exactly
those rows: while metrics.csv cannot be written, checkpoint.pt waits.
"""
from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from zenrl.algos import TrainConfig
from zenrl.algos.algorithm import Updater

from .checkpoints import checkpoint_state, save_checkpoint
from .run_files import CHECKPOINT, VISITED, FailedWrites
from .stats import RunStats
from .visited import VisitedStates

METRICS = "metrics.csv"
THEN = {METRICS: f"its rows wait in memory, and {CHECKPOINT} waits for them; training goes on and tries again at "
                 "the next checkpoint"}
THEN_OTHERS = "training goes on and tries again at the next checkpoint"


class CheckpointWriter:
    def __init__(self, cfg: TrainConfig, run_dir: Path, updater: Updater, stats: RunStats, visited: VisitedStates, log,
                 writes: FailedWrites, clock: Callable[[], float], written_env_steps: int | None = None):
        """``log``: the run's MetricsLog; ``writes``: where failed writes are said; ``clock``: the loop's,
        which the --checkpoint-every interval counts; ``written_env_steps``: the env steps of the
        checkpoint.pt on disk (a resumed run's), None when there is none."""
        self.cfg, self.run_dir, self.clock = cfg, Path(run_dir), clock
        self.updater, self.stats, self.visited, self.log, self.writes = updater, stats, visited, log, writes
        self.written_env_steps = written_env_steps
        self.last = clock()  # when the last timed checkpoint was written (or the run began)

    def due(self, now: float) -> bool:
        """Whether the --checkpoint-every interval is up at ``now`` (on the clock)."""
        return bool(self.cfg.checkpoint_every) and now - self.last >= self.cfg.checkpoint_every

    def save(self) -> bool:
        """metrics.csv's waiting rows, checkpoint.pt and visited.npz, as the --checkpoint-every timer asks.
        A file that cannot be written is said (once for each file and reason) and tried again at the next
        checkpoint, and training goes on; False then."""
        self.last = self.clock()
        failed = self.write(self.log.flush())
        for name, exc in failed.items():
            self.writes.failed(name, exc, THEN.get(name, THEN_OTHERS))
        skipped = {CHECKPOINT} if METRICS in failed else set()  # not tried: it waits for the rows
        for name in {METRICS, CHECKPOINT, VISITED} - set(failed) - skipped:
            self.writes.written(name)
        return not failed

    def write(self, metrics_error: OSError | None) -> dict[str, OSError]:
        """checkpoint.pt, unless ``metrics_error`` says metrics.csv's rows could not all be written, and
        visited.npz; {file: error} of those that could not be written, metrics.csv's included."""
        failed = {}
        if metrics_error is not None:
            failed[METRICS] = metrics_error
        else:
            try:
                save_checkpoint(self.run_dir / CHECKPOINT, checkpoint_state(self.cfg, self.updater, self.stats))
                self.written_env_steps = self.stats.env_steps
            except OSError as exc:
                failed[CHECKPOINT] = exc
        try:
            self.visited.save(self.run_dir / VISITED)
        except OSError as exc:
            failed[VISITED] = exc
        return failed
