"""A grid of training runs trained (``zenrl compare``, ``zenrl sweep``, ``zenrl.compare``, ``zenrl.sweep``, the
quality benchmark), as many at once as the cores hold, with a line as each run ends.

    runs = run_grid(settings, seeds=3, out_dir=Path("report"))    # finished runs are kept, not repeated

Every run is an ordinary run directory under ``out_dir/runs``; a run counts as finished when its
summary.json says so, so a grid stopped half-way picks up where it left off: a run stopped before its
end is kept aside and run again, and a summary.json or metrics.csv no finished run writes is refused in
one line naming it, before any run starts (grid_files.py). Each run is a child process (grid_runs.py).
"""
from __future__ import annotations

import os
import time
from concurrent.futures import FIRST_COMPLETED, wait
from itertools import product
from pathlib import Path

from zenrl.actors.envs import registered_for_children

from .errors import TrainingError
from .grid_files import keep_aside, read_metrics, read_summary
from .grid_runs import GridRunFailed, GridRuns
from .grid_settings import Setting, run_dir_of, seed_list
from .runlock import in_use_error, is_locked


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

