"""Grids of training runs and their report: ``zenrl compare`` (algorithms) and ``zenrl sweep``
(settings of one algorithm), and the quality benchmark.

    settings = compare_settings(["dqn", "ppo"])                   # or sweep_settings("ppo", ["clip_eps=0.1,0.2"])
    runs = run_grid(settings, seeds=3, out_dir=Path("report"))    # finished runs are kept, not repeated
    write_report(settings, runs, out_dir)                          # table.md, table.csv, curves PNGs

Every run is an ordinary run directory under ``out_dir/runs``; a run counts as finished when its
summary.json says so, so a grid stopped half-way picks up where it left off: a run stopped before its
end is kept aside and run again, and a summary.json or metrics.csv no finished run writes is refused in
one line naming it, before any run starts (grid_files.py). ``run_experiments`` is
what the two commands do with their flags.
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import time
import typing
import warnings
from concurrent.futures import FIRST_COMPLETED, wait
from itertools import product
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pandas as pd

from zenrl.actors.envs import SOLVE_WINDOW, registered_for_children
from zenrl.algos import ConfigError, TrainConfig, get_algorithm
from zenrl.algos.config import flag_name
from zenrl.launch.options import converted_settings, fits_here, unknown_setting_message

from .errors import TrainingError
from .grid_files import keep_aside, read_metrics, read_summary
from .grid_runs import GridRunFailed, GridRuns
from .runlock import in_use_error, is_locked

RESERVED = ("algo", "seed", "run_dir", "run_id", "mode")  # what a grid sets itself, or for every run alike


class Setting(NamedTuple):
    name: str  # what the report calls it: "ppo", or "ppo clip_eps=0.1"
    algo: str
    overrides: dict

    @property
    def slug(self) -> str:
        return self.name.replace(" ", "_").replace("=", "-").replace(",", "_")

    def config(self, seed: int, run_dir: Path, **common) -> TrainConfig:
        cfg = get_algorithm(self.algo).config(**{**common, **self.overrides, "seed": seed, "run_dir": str(run_dir),
                                                 "run_id": f"{self.slug}-s{seed}"[:64].replace("/", "_")})
        return fits_here(cfg)  # every run of the grid held to what this machine's memory holds, as train is


def compare_settings(algos: list[str]) -> list[Setting]:
    if not algos:
        raise ConfigError("--algos names no algorithm; give e.g. dqn,reinforce,ac,ppo")
    if len(set(algos)) < len(algos):
        raise ConfigError(f"--algos {','.join(algos)} names an algorithm twice")
    for algo in algos:
        get_algorithm(algo)  # raises for an unknown name
    return [Setting(algo, algo, {}) for algo in algos]


def sweep_settings(algo: str, assignments: list[str]) -> list[Setting]:
    """``["lr=1e-3,3e-4", "hidden=64,64"]``: every combination of the listed values. A value list is
    split on commas, except for ``hidden``, whose value is itself a comma list: separate its
    alternatives with ``/`` (``hidden=64,64/128,128``)."""
    config_cls = get_algorithm(algo).config
    fields = {f.name: f for f in dataclasses.fields(config_cls)}
    hints = typing.get_type_hints(config_cls)
    axes: list[tuple[str, list]] = []
    for assignment in assignments:
        name, _, values = assignment.partition("=")
        name = name.strip().lstrip("-").replace("-", "_")
        if name and name not in fields and values:
            raise ConfigError(f"--set {assignment!r}: {unknown_setting_message(name, algo)}")
        if name not in fields or not values:
            raise ConfigError(f"--set {assignment!r}: expected NAME=V1,V2,... with NAME one of {algo}'s settings "
                              f"(e.g. {', '.join(sorted(fields)[:6])}, ...)")
        if name in (axis for axis, _ in axes):
            raise ConfigError(f"--set {name} given twice; list its values once: --set {name}=V1,V2")
        if name in RESERVED:
            raise ConfigError(f"--set {name}: set by the sweep itself")
        raw = values.split("/") if name == "hidden" else values.split(",")
        axes.append((name, [_parse(hints[name], v.strip(), name) for v in raw]))
    return grid_of(algo, axes)


def grid_settings(algo: str, grid: dict) -> list[Setting]:
    """``{"gamma": [0.99, 0.9], "hidden": [(64, 64), (128, 128)]}``: every combination of the listed
    values, each a Python value or a flag's text, converted and checked as ``zenrl.train`` does."""
    config_cls = get_algorithm(algo).config
    if not isinstance(grid, dict) or not grid:
        raise ConfigError(f"the grid must be a dict of {algo}'s settings and their values, e.g. "
                          "{'gamma': [0.99, 0.9]}")
    axes: list[tuple[str, list]] = []
    for name, values in grid.items():
        name = str(name).replace("-", "_")
        if name in RESERVED:
            raise ConfigError(f"{flag_name(name)}: set by the sweep itself")
        if isinstance(values, (str, bytes)) or not hasattr(values, "__iter__") or not list(values):
            raise ConfigError(f"{flag_name(name)}: give a list of values to sweep, got {values!r}")
        axes.append((name, [converted_settings(config_cls, {name: value})[name] for value in values]))
    return grid_of(algo, axes)


def grid_of(algo: str, axes: list[tuple[str, list]]) -> list[Setting]:
    """One Setting per combination of the axes' values, each checked now, before anything runs."""
    settings = []
    for combination in product(*(values for _, values in axes)):
        overrides = dict(zip((name for name, _ in axes), combination))
        label = " ".join(f"{name}={value}" for name, value in overrides.items())
        setting = Setting(f"{algo} {label}", algo, overrides)
        if setting.slug in {s.slug for s in settings}:
            raise ConfigError(f"{label} is in the grid twice: list each value once")
        setting.config(0, Path("unused"))  # refuse a bad value now, before anything runs
        settings.append(setting)
    return settings


def _parse(kind, text: str, name: str):
    try:
        if kind is bool:
            if text.lower() not in ("true", "false", "1", "0", "yes", "no"):
                raise ValueError(text)
            return text.lower() in ("true", "1", "yes")
        return kind(text)
    except ValueError:
        raise ConfigError(f"{flag_name(name)}: {text!r} is not a {kind.__name__}") from None


def finished_with_progress(futures, total: int, every_s: float = 10.0):
    """The futures as they finish; between finishes, a line every ``every_s`` seconds says how far the
    grid is, so a long grid never sits silent."""
    pending, started = set(futures), time.monotonic()
    while pending:
        done, pending = wait(pending, timeout=every_s, return_when=FIRST_COMPLETED)
        yield from done
        if pending and not done:
            finished = total - len(pending)
            elapsed = time.monotonic() - started
            eta = f", about {elapsed / finished * len(pending):.0f} s to go" if finished else ""
            print(f"zenrl: {finished}/{total} runs done, {len(pending)} to go, {elapsed:.0f} s so far{eta}",
                  flush=True)


def parallel_jobs(mode: str, actors: int) -> int:
    """Runs at once without oversubscribing the cores: an in-process run uses one, a processes-mode
    run one for its learner and one per actor."""
    per_run = 1 if mode == "inprocess" else 1 + actors
    return max(1, (os.cpu_count() or 1) // per_run)


def run_dir_of(out_dir: Path, setting: Setting, seed: int) -> Path:
    return Path(out_dir) / "runs" / f"{setting.slug}-seed{seed}"


def seed_list(seeds: int | list[int]) -> list[int]:
    """Seeds 0..seeds-1, or the seeds listed; refused unless there is at least one, each >= 0."""
    if isinstance(seeds, bool) or not isinstance(seeds, (int, np.integer, list, tuple, range)):
        raise ConfigError(f"seeds must be a count or a list of seeds, got {seeds!r}")
    if isinstance(seeds, (int, np.integer)):
        if seeds < 1:
            raise ConfigError(f"--seeds must be > 0, got {seeds}")
        return list(range(int(seeds)))
    listed = list(seeds)
    if not listed or any(isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 0 for s in listed) \
            or len(set(listed)) < len(listed):
        raise ConfigError(f"seeds must list distinct whole numbers >= 0, got {seeds!r}")
    return [int(s) for s in listed]


def run_grid(settings: list[Setting], seeds: int | list[int], out_dir: Path, jobs: int | None = None,
             **common) -> list[dict]:
    """Train every setting on seeds 0..seeds-1, or on the seeds listed (skipping finished runs); returns
    every summary, each with ``setting`` added."""
    seeds = seed_list(seeds)
    out_dir = Path(out_dir)
    common = {"mode": "inprocess", "stop_when_solved": True, "progress_every": 0.0, **common}
    jobs = jobs or parallel_jobs(common["mode"], common.get("actors", 1))
    todo, summaries, stopped = [], [], []
    for setting, seed in product(settings, seeds):
        run_dir = run_dir_of(out_dir, setting, seed)
        if (run_dir / "summary.json").exists() or (run_dir / "summary.json").is_symlink():
            summary = read_summary(run_dir / "summary.json", seed)  # RunFileError: one line naming it
            if summary is not None:
                read_metrics(run_dir)  # its curves are drawn from it: refused now, before any run starts
                summaries.append({**summary, "setting": setting.name})
                continue
            if is_locked(run_dir):  # a resume of it going on: it is not the grid's to move
                raise in_use_error("--out", run_dir)
            stopped.append(run_dir)
        todo.append((setting, seed, setting.config(seed, run_dir, **common)))
    out_dir.mkdir(parents=True, exist_ok=True)  # once every run's config and files have passed their checks
    for run_dir in stopped:
        print(f"zenrl: {run_dir} was stopped before its end: kept as {keep_aside(run_dir).name}, run again",
              flush=True)
    print(f"zenrl: {len(settings)} setting(s) x {len(seeds)} seed(s): {len(summaries)} finished already, "
          f"{len(todo)} to run, {jobs} at a time", flush=True)
    done, failed = len(summaries), []
    # Every run is a `zenrl train` child (grid_runs.py): an env id registered only here goes to them with
    # its registration, refused before any run starts if it cannot
    with registered_for_children(*sorted({cfg.env_id for _, _, cfg in todo})), GridRuns(jobs) as runs:
        futures = {runs.submit(cfg): (setting, seed) for setting, seed, cfg in todo}
        for future in finished_with_progress(futures, len(todo)):
            setting, seed = futures[future]
            done += 1
            try:
                summary = {**future.result(), "setting": setting.name}
            except GridRunFailed as exc:
                failed.append(f"{setting.name} seed {seed}")
                print(f"[{done}/{len(settings) * len(seeds)}] {setting.name} seed {seed}: failed: {exc}", flush=True)
                continue
            summaries.append(summary)
            solved = (f"solved at {summary['solved_wall_s']:.1f} s / {summary['solved_env_steps']:,} steps"
                      if summary["solved"] else "not solved")
            print(f"[{done}/{len(settings) * len(seeds)}] {setting.name} seed {seed}: {solved}, greedy eval "
                  f"{summary['eval_mean']:.1f} +/- {summary['eval_std']:.1f}", flush=True)
    if failed:
        raise TrainingError(f"{len(failed)} of {len(todo)} runs failed ({', '.join(failed)}; each said why above); "
                            f"the same grid with the same out ({out_dir}) trains them again and keeps the others")
    return summaries


# --- the report ---------------------------------------------------------------------------

def summarise(name: str, runs: list[dict]) -> dict:
    """One table row: seeds solved, medians of what it took, the greedy evaluation, the worst seed."""
    solved = [r for r in runs if r["solved"]]
    worst = min(runs, key=lambda r: (r["eval_mean"] if r["eval_mean"] is not None else -np.inf))

    def median(values):
        values = [v for v in values if v is not None]
        return statistics.median(values) if values else None
    return {
        "setting": name,
        "seeds solved": f"{len(solved)}/{len(runs)}",
        "median wall s to solve": median([r["solved_wall_s"] for r in solved]),
        "median env steps to solve": whole(median([r["solved_env_steps"] for r in solved])),
        "eval mean (median over seeds)": median([r["eval_mean"] for r in runs]),
        "eval std (median over seeds)": median([r["eval_std"] for r in runs]),
        "worst seed": worst["seed"],
        "worst seed eval": worst["eval_mean"],
        "worst seed solved": worst["solved"],
    }


def whole(x: float | None) -> int | None:
    """A count that a median may have made a float (the median of two step counts) is a count again."""
    return None if x is None else int(round(x))


def cell(x) -> str:
    """How a table prints a value, the same in the terminal and in table.md: counts with thousands
    separators, other numbers to one decimal, a missing value as nothing."""
    if x is None or (isinstance(x, float) and np.isnan(x)):
        return ""
    if isinstance(x, (bool, np.bool_)):
        return str(bool(x))
    if isinstance(x, (int, np.integer)):
        return f"{x:,}"
    if isinstance(x, (float, np.floating)):
        return f"{x:,.1f}"
    return str(x)


def markdown_table(frame: pd.DataFrame) -> str:
    lines = ["| " + " | ".join(frame.columns) + " |", "|" + "---|" * len(frame.columns)]
    lines += ["| " + " | ".join(cell(x) for x in row) + " |" for row in frame.astype(object).itertuples(index=False)]
    return "\n".join(lines) + "\n"


def text_table(frame: pd.DataFrame) -> str:
    return frame.astype(object).map(cell).to_string(index=False)


def curve_band(run_dirs: list[Path], x: str, grid: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The rolling-mean return of each run on ``grid`` (NaN beyond a run's end); median, min, max."""
    curves = []
    for run_dir in run_dirs:
        metrics = read_metrics(run_dir)
        episodes = metrics[metrics["kind"] == "episode"]
        if len(episodes) == 0:
            continue
        rolling = episodes["episode_return"].rolling(SOLVE_WINDOW).mean().to_numpy()  # NaN until the window is full
        xs = episodes[x].to_numpy(dtype=float)
        curve = np.interp(grid, xs, rolling, left=np.nan, right=np.nan)
        curves.append(curve)
    if not curves:
        nan = np.full_like(grid, np.nan)
        return nan, nan, nan
    stack = np.vstack(curves)
    with warnings.catch_warnings():  # columns past every run's end are all-NaN, and stay NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmedian(stack, 0), np.nanmin(stack, 0), np.nanmax(stack, 0)


def plot_curves(settings: list[Setting], runs: list[dict], out_dir: Path, threshold: float | None) -> list[Path]:
    # Without pyplot: zenrl.compare and zenrl.sweep draw these in a notebook's process, whose backend
    # is the notebook's to choose
    from matplotlib.figure import Figure
    written = []
    seeds_of = {s.name: sorted(r["seed"] for r in runs if r["setting"] == s.name) for s in settings}
    for x, label, filename in (("env_steps", "env steps", "curves_env_steps.png"),
                               ("wall_s", "wall time (s)", "curves_wall_time.png")):
        end = max((_last(out_dir, s, seed, x) for s in settings for seed in seeds_of[s.name]), default=1.0)
        grid = np.linspace(0, end, 400)
        fig = Figure(figsize=(10, 5.5), layout="constrained")
        ax = fig.subplots()
        for setting in settings:
            dirs = [run_dir_of(out_dir, setting, seed) for seed in seeds_of[setting.name]]
            median, low, high = curve_band(dirs, x, grid)
            (line,) = ax.plot(grid, median, lw=2, label=f"{setting.name} ({len(dirs)} seeds)")
            ax.fill_between(grid, low, high, color=line.get_color(), alpha=0.2)
        if threshold is not None:
            ax.axhline(threshold, color="black", ls="--", lw=1, label=f"solved ({threshold:g})")
        ax.set_xlabel(label)
        ax.set_ylabel(f"return, rolling mean of {SOLVE_WINDOW} episodes")
        ax.set_title(f"Median over seeds, band from the worst to the best seed, against {label}")
        ax.grid(alpha=0.3)
        ax.legend(loc="lower right", fontsize=8)
        path = out_dir / filename
        fig.savefig(path, dpi=100)
        written.append(path)
    return written


def _last(out_dir: Path, setting: Setting, seed: int, x: str) -> float:
    metrics = read_metrics(run_dir_of(out_dir, setting, seed))
    return float(metrics[x].max()) if len(metrics) else 0.0


def write_report(settings: list[Setting], runs: list[dict], out_dir: Path) -> pd.DataFrame:
    out_dir = Path(out_dir)
    table = pd.DataFrame([summarise(s.name, [r for r in runs if r["setting"] == s.name]) for s in settings],
                         dtype=object)  # a count stays an int beside a setting that never solved
    table.to_csv(out_dir / "table.csv", index=False)
    (out_dir / "table.md").write_text(markdown_table(table))
    runs_frame = pd.DataFrame(runs).drop(columns=["rejected", "actors_seen"], errors="ignore")
    runs_frame.sort_values(["setting", "seed"]).to_csv(out_dir / "runs.csv", index=False)
    from zenrl.actors.envs import env_info
    threshold = env_info(get_algorithm(settings[0].algo).config().env_id).reward_threshold
    plot_curves(settings, runs, out_dir, threshold)
    return table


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


def default_out(command: str) -> Path:
    return Path(f"reports/{command}-{time.strftime('%Y%m%d-%H%M%S')}")


def run_experiments(args: argparse.Namespace) -> None:
    """``zenrl compare`` or ``zenrl sweep`` (``args.command``): the grid, then its report in ``--out``."""
    seed_list(args.seeds)
    settings = (compare_settings([a.strip() for a in args.algos.split(",") if a.strip()])
                if args.command == "compare" else sweep_settings(args.algo, args.set))
    out = Path(args.out) if args.out else default_out(args.command)
    common = {"mode": args.mode, "stop_when_solved": args.stop_when_solved}
    if args.steps is not None:
        common["steps"] = args.steps
    table, _ = run_report(settings, args.seeds, out, jobs=args.jobs, **common)
    print(text_table(table))
    print(f"zenrl {args.command}: report in {out} (table.md, table.csv, runs.csv, curves_*.png)")
