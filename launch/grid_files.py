"""The run files a grid (``zenrl compare``, ``zenrl sweep``, ``zenrl.compare``, ``zenrl.sweep``) reads, read
with the checked readers every other command uses: a summary.json or metrics.csv that no finished run
writes is refused in one line naming the file (RunFileError), before any run starts.

    summary = read_summary(run_dir / "summary.json", seed=0)    # None: a stopped run, to run again
    metrics = read_metrics(run_dir)                              # metrics.csv as a DataFrame

A run whose summary says it was stopped before its end (``stopped_by``: Ctrl-C, a signal) is not a
finished run: the grid keeps it aside (``keep_aside``) and trains it again, as the quality benchmark does.
"""
from __future__ import annotations

import numbers
from pathlib import Path

import pandas as pd

from zenrl.learner.metrics_file import read_metrics as read_metrics_file
from zenrl.learner.run_files import RunFileError, read_json

# What the grid's report takes from each summary, and what a finished run writes there
NUMBER_OR_NONE = ("eval_mean", "eval_std", "solved_wall_s", "solved_env_steps")
PLOTTED = ("env_steps", "wall_s", "episode_return")  # the curves' columns of metrics.csv


def read_summary(path: Path, seed: int) -> dict | None:
    """summary.json of the grid's run of ``seed``: the summary of a finished run, None for a run stopped
    before its end; RunFileError naming the file for one that is no finished run's summary of that seed."""
    summary = read_json(path)
    if summary.get("stopped_by") is not None:
        return None
    problem = _summary_problem(summary, seed)
    if problem:
        raise RunFileError(f"{path}: {problem}, which no finished run's summary is; move the run out of the grid "
                           "to train it again")
    return summary


def _summary_problem(summary: dict, seed: int) -> str | None:
    if "stopped_by" not in summary:
        return "it has no stopped_by"
    if summary.get("seed") != seed or isinstance(summary.get("seed"), bool):
        return f"its seed is {summary.get('seed')!r}, not {seed}"
    if not isinstance(summary.get("solved"), bool):
        return "its solved is not true or false"
    for name in NUMBER_OR_NONE:
        value = summary.get(name, "missing")
        if value is not None and (isinstance(value, bool) or not isinstance(value, numbers.Real)):
            return f"its {name} is {str(value)[:20]!r}, not a number"
    if summary["solved"] and (summary["solved_wall_s"] is None or summary["solved_env_steps"] is None):
        return "it says solved without solved_wall_s and solved_env_steps"
    return None


def read_metrics(run_dir: Path) -> pd.DataFrame:
    """metrics.csv of a grid's run, checked as ``zenrl.Run`` checks it, with the columns its curves plot."""
    path = Path(run_dir) / "metrics.csv"
    if not path.is_file():
        raise RunFileError(f"{path}: no such file, which every finished run has")
    metrics = read_metrics_file(path)
    missing = [name for name in PLOTTED if name not in metrics.columns]
    if missing:
        raise RunFileError(f"{path}: it has no {', '.join(missing)} column, which every run logs")
    return metrics


def keep_aside(run_dir: Path) -> Path:
    """Renames ``run_dir`` to the first free RUN_DIR.stopped-K beside it (kept, never deleted)."""
    run_dir = Path(run_dir)
    aside = next(run_dir.with_name(f"{run_dir.name}.stopped-{k}") for k in range(1, 10**6)
                 if not run_dir.with_name(f"{run_dir.name}.stopped-{k}").exists())
    run_dir.rename(aside)
    return aside
