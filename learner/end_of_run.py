"""The end of a learner's run, once its actors are told to stop: the last checkpoint, the greedy
evaluation, summary.json, and what the run directory holds when some of them cannot be written.

    end = EndOfRun(cfg, run_dir, checkpoints, best)
    summary = end.finish(updater, stats, mode, actors, wall_s, busy_fraction, log.close(), stopped_by, counts)
"""
from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from zenrl.actors.evaluate import greedy_episodes
from zenrl.algos import TrainConfig
from zenrl.algos.algorithm import Updater
from zenrl.protocol import spans

from .best import BestPolicy, final_evaluation
from .checkpoint_writer import METRICS, CheckpointWriter
from .hints import resume_advice
from .run_files import CHECKPOINT, RunFilesNotWritten, os_reason, write_json
from .stats import RunStats

SUMMARY = "summary.json"


class EndOfRun:
    def __init__(self, cfg: TrainConfig, run_dir: Path, checkpoints: CheckpointWriter, best: BestPolicy):
        self.cfg, self.run_dir, self.checkpoints, self.best = cfg, Path(run_dir), checkpoints, best

    def finish(self, updater: Updater, stats: RunStats, mode: str, actors: int, wall_s: float, busy_fraction: float,
               metrics_error: OSError | None, stopped_by: Callable[[], str | None],
               counts: Callable[[], dict]) -> dict:
        """Save the checkpoint, evaluate the greedy policy and write summary.json; the summary. ``mode``
        and ``actors`` say how the run ran, ``metrics_error`` why metrics.csv's last rows could not be
        written (None: they were); ``stopped_by()`` says what ended it and ``counts()`` what the learner
        refused and skipped, asked once the evaluation is done. Files that cannot be written (a full disk)
        do not stop the others: RunFilesNotWritten names them at the end, after summary.json is written if
        it can be."""
        cfg = self.cfg
        with spans.span("save"):
            failed = self.checkpoints.write(metrics_error)
        if cfg.progress_every and cfg.eval_episodes:
            print(f"zenrl: evaluating the greedy policy over {cfg.eval_episodes} episodes ...", flush=True)
        with spans.span("final evaluation"):
            evaluation = greedy_episodes(updater.policy, cfg.env_id, cfg.eval_episodes, cfg.seed, cfg.env_kwargs_dict)
        run = {"algo": cfg.algo, "env_id": cfg.env_id, "seed": cfg.seed, "mode": mode, "actors": actors,
               "run_id": cfg.run_id, "run_dir": str(self.run_dir)}
        summary = stats.summary(run, stopped_by(), evaluation, wall_s, busy_fraction, counts())
        summary["best"] = self.best.summary(final_evaluation(updater.policy, cfg))
        try:
            with spans.span("save"):
                write_json(self.run_dir / SUMMARY, summary)
        except OSError as exc:
            failed[SUMMARY] = exc
        if failed:
            raise RunFilesNotWritten(self.unwritten(failed, stats.env_steps))
        return summary

    def unwritten(self, failed: dict[str, OSError], env_steps: int) -> str:
        """What the end of a run at ``env_steps`` could not write, and what the run directory holds instead."""
        names = ", ".join(f"{name} ({os_reason(exc)})" for name, exc in failed.items())
        written_env_steps = self.checkpoints.written_env_steps
        if CHECKPOINT in failed or METRICS in failed:
            kept = (f"{CHECKPOINT} there holds the run at {written_env_steps:,} env steps of "
                    f"{env_steps:,}: " if written_env_steps is not None else "")
        else:
            kept = f"{CHECKPOINT} holds the run at {env_steps:,} env steps: "
        summary = "" if SUMMARY in failed else f"; {SUMMARY} is written"
        return f"{self.run_dir}: could not write {names}{summary}; {kept}" \
               f"{resume_advice(self.run_dir, written_env_steps)}"
