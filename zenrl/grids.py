"""``zenrl.compare`` and ``zenrl.sweep``: grids of runs over several seeds, from Python, and the report
of a grid that they, the ``zenrl compare`` and ``zenrl sweep`` commands and the quality benchmark write.

    table, runs = zenrl.compare(["dqn", "ppo"], seeds=2, steps=50_000)
    table, runs = zenrl.sweep("dqn", {"gamma": [0.99, 0.95, 0.9]}, seeds=2, steps=30_000)
    zenrl.plots.learning_curve(runs, labels=[f"gamma {run.config['gamma']}" for run in runs])

Each writes the report into ``out`` (table.md, table.csv, runs.csv, curves_*.png) beside the runs, and a
finished run found there is kept, not trained again. The grid is ``zenrl.launch.grid``'s; its curves
are ``zenrl.plots.learning_curve``'s. This module imports neither torch nor matplotlib until the
grid's runs are done: the process that runs a grid only waits on its children.
"""
from __future__ import annotations

from itertools import product
from pathlib import Path
from typing import TYPE_CHECKING

import pandas as pd

from zenrl.actors.envs import SOLVE_WINDOW
from zenrl.algos import ConfigError, get_algorithm
from zenrl.launch.grid import run_grid
from zenrl.launch.grid_settings import Setting, compare_settings, default_out, grid_settings, run_dir_of, seed_list
from zenrl.launch.grid_tables import write_tables
from zenrl.launch.options import converted_settings

if TYPE_CHECKING:
    from zenrl.runs import Run

# What the report's learning curves are drawn against, and the file of each
CURVES = {"env_steps": "curves_env_steps.png", "wall_s": "curves_wall_time.png"}


def compare(algos=("dqn", "reinforce", "ac", "ppo"), seeds=3, out: str | Path | None = None,
            jobs: int | None = None, **settings) -> tuple[pd.DataFrame, list[Run]]:
    """Train each of ``algos`` on ``seeds`` (a count, seeds 0..K-1, or a list), every run with
    ``settings`` (any ``zenrl.train`` setting they all have, e.g. ``steps=50_000``). Returns the report's
    table (one row per algorithm, as ``zenrl compare`` prints it) and the runs, algorithm by algorithm,
    seed by seed."""
    if isinstance(algos, str):
        algos = [a.strip() for a in algos.split(",") if a.strip()]
    return _report("compare", compare_settings(list(algos)), seeds, out, jobs, settings)


def sweep(algo: str, grid: dict, seeds=3, out: str | Path | None = None, jobs: int | None = None,
          **settings) -> tuple[pd.DataFrame, list[Run]]:
    """Train ``algo`` at every combination of ``grid``'s values (``{"gamma": [0.99, 0.9]}``; Python
    values or a flag's text) on ``seeds``, every run with ``settings``. Returns the report's table (one
    row per combination) and the runs, combination by combination, seed by seed."""
    return _report("sweep", grid_settings(algo, grid), seeds, out, jobs, settings)


def _report(command: str, grid: list[Setting], seeds, out, jobs, settings: dict) -> tuple[pd.DataFrame, list[Run]]:
    """As the commands do, runs default to mode="inprocess" and stop_when_solved=True, so that a grid
    finishes soon; mode="processes" and stop_when_solved=False give zenrl.train's behaviour."""
    from zenrl.runs import Run
    for name in settings:
        if name.replace("-", "_") in ("algo", "seed", "run_dir", "run_id"):
            raise ConfigError(f"{name} is set by the grid for each run; give seeds= and out= instead")
    common = {"mode": "inprocess", "stop_when_solved": True, **settings}
    # Each algorithm of the grid converts and checks them; a setting means the same type to all of them
    converted = [converted_settings(get_algorithm(algo).config, common)
                 for algo in dict.fromkeys(setting.algo for setting in grid)][0]
    table, run_dirs = run_report(grid, seeds, Path(out) if out else default_out(command), jobs=jobs, **converted)
    return table, [Run(run_dir) for run_dir in run_dirs]


def run_report(settings: list[Setting], seeds: int | list[int], out: Path, jobs: int | None = None,
               **common) -> tuple[pd.DataFrame, list[Path]]:
    """The grid (``run_grid``), then its report in ``out`` (``write_report``): returns the table and the
    run directory of every setting and seed, in that order."""
    seeds = seed_list(seeds)
    if jobs is not None and (isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1):
        raise ConfigError(f"--jobs must be > 0, got {jobs!r}")
    out = Path(out)
    runs = run_grid(settings, seeds, out, jobs=jobs, **common)
    table = write_report(settings, runs, out)
    return table, [run_dir_of(out, setting, seed) for setting, seed in product(settings, seeds)]


def write_report(settings: list[Setting], runs: list[dict], out_dir: Path) -> pd.DataFrame:
    """The tables (``zenrl.launch.grid_tables``) and the learning curves (``draw_curves``) of the grid's
    finished ``runs`` (their summaries, each with ``setting``) in ``out_dir``; returns the table."""
    table = write_tables(settings, runs, out_dir)
    draw_curves(settings, runs, out_dir)
    return table


def draw_curves(settings: list[Setting], runs: list[dict], out_dir: Path) -> list[Path]:
    """The rolling-mean return of every run, one colour per setting, against env steps and against wall
    time (``zenrl.plots.learning_curve``), as the PNGs of ``CURVES`` in ``out_dir``."""
    from zenrl import plots  # matplotlib, without pyplot: a notebook's backend is the notebook's to choose
    from zenrl.runs import Run
    out_dir = Path(out_dir)
    order = {s.name: i for i, s in enumerate(settings)}
    finished = sorted((r for r in runs if r["setting"] in order), key=lambda r: (order[r["setting"]], r["seed"]))
    if not finished:
        return []
    by_name = {s.name: s for s in settings}
    seeds = {name: sum(r["setting"] == name for r in finished) for name in order}
    curves = [Run(run_dir_of(out_dir, by_name[r["setting"]], r["seed"])) for r in finished]
    labels = [f"{r['setting']} ({seeds[r['setting']]} seeds)" for r in finished]
    written = []
    for x, filename in CURVES.items():
        figure = plots.learning_curve(curves, window=SOLVE_WINDOW, x=x, labels=labels)
        figure.savefig(out_dir / filename, dpi=100)
        written.append(out_dir / filename)
    return written


__all__ = ["compare", "sweep"]
