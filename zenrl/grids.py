"""``zenrl.compare`` and ``zenrl.sweep``: grids of runs over several seeds, from Python, through the
code of the ``zenrl compare`` and ``zenrl sweep`` commands (``zenrl.launch.experiments``).

    table, runs = zenrl.compare(["dqn", "ppo"], seeds=2, steps=50_000)
    table, runs = zenrl.sweep("dqn", {"gamma": [0.99, 0.95, 0.9]}, seeds=2, steps=30_000)
    zenrl.plots.learning_curve(runs, labels=[f"gamma {run.config['gamma']}" for run in runs])

Each writes the commands' report into ``out`` (table.md, table.csv, runs.csv, curves_*.png) beside the
runs, and a finished run found there is kept, not trained again.
"""
from __future__ import annotations

from pathlib import Path

import pandas as pd

from zenrl.algos import ConfigError, get_algorithm
from zenrl.launch import experiments
from zenrl.launch.options import converted_settings
from zenrl.runs import Run


def compare(algos=("dqn", "reinforce", "ac", "ppo"), seeds=3, out: str | Path | None = None,
            jobs: int | None = None, **settings) -> tuple[pd.DataFrame, list[Run]]:
    """Train each of ``algos`` on ``seeds`` (a count, seeds 0..K-1, or a list), every run with
    ``settings`` (any ``zenrl.train`` setting they all have, e.g. ``steps=50_000``). Returns the report's
    table (one row per algorithm, as ``zenrl compare`` prints it) and the runs, algorithm by algorithm,
    seed by seed."""
    if isinstance(algos, str):
        algos = [a.strip() for a in algos.split(",") if a.strip()]
    grid = experiments.compare_settings(list(algos))
    return _report("compare", grid, seeds, out, jobs, settings)


def sweep(algo: str, grid: dict, seeds=3, out: str | Path | None = None, jobs: int | None = None,
          **settings) -> tuple[pd.DataFrame, list[Run]]:
    """Train ``algo`` at every combination of ``grid``'s values (``{"gamma": [0.99, 0.9]}``; Python
    values or a flag's text) on ``seeds``, every run with ``settings``. Returns the report's table (one
    row per combination) and the runs, combination by combination, seed by seed."""
    return _report("sweep", experiments.grid_settings(algo, grid), seeds, out, jobs, settings)


def _report(command: str, grid: list, seeds, out, jobs, settings: dict) -> tuple[pd.DataFrame, list[Run]]:
    """As the commands do, runs default to mode="inprocess" and stop_when_solved=True, so that a grid
    finishes soon; mode="processes" and stop_when_solved=False give zenrl.train's behaviour."""
    for name in settings:
        if name.replace("-", "_") in ("algo", "seed", "run_dir", "run_id"):
            raise ConfigError(f"{name} is set by the grid for each run; give seeds= and out= instead")
    common = {"mode": "inprocess", "stop_when_solved": True, **settings}
    # Each algorithm of the grid converts and checks them; a setting means the same type to all of them
    converted = [converted_settings(get_algorithm(algo).config, common)
                 for algo in dict.fromkeys(setting.algo for setting in grid)][0]
    table, run_dirs = experiments.run_report(grid, seeds, Path(out) if out else experiments.default_out(command),
                                             jobs=jobs, **converted)
    return table, [Run(run_dir) for run_dir in run_dirs]


__all__ = ["compare", "sweep"]
