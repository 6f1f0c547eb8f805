"""How well each algorithm learns Acrobot-v1 with its defaults, over many seeds; or, paired, whether
one configuration or install (B) learns better than another (A) on the same seeds.

    python -m bench.quality [--algos dqn,reinforce,ac,ppo] [--seeds 20] [--actors 1] [--mode processes]
                            [--eval-episodes 500] [--out bench/results] [--stop-when-solved]
    python -m bench.quality --paired A B --algos ppo --seeds 0-19 --mode inprocess [--out bench/paired] ...

The statistics follow Agarwal et al. 2021 ("Deep RL at the Edge of the Statistical Precipice";
bench/rlstats.py): each run is one seed trained with ``zenrl train --algo A --seed S`` for the
algorithm's whole default budget (or to its first solve with ``--stop-when-solved``), its greedy policy
evaluated at the end over ``--eval-episodes`` (500) fresh episodes. Per algorithm the report gives the
interquartile mean (IQM) and the median of the runs' evaluations, each with a percentile bootstrap 95%
interval over runs; the stall rate (runs with any greedy episode at the time limit) with its Wilson
95% interval; the worst run; and the median wall seconds and env steps to solve. Give 20 seeds or more
(the default): fewer cannot tell a few points apart. It writes OUT/quality.md and OUT/quality.csv,
and, as ``zenrl compare`` does, table.md, runs.csv and the learning curves (curves_*.png). Finished
runs under OUT/runs are kept: rerun with the same --out to finish a stopped benchmark.

``--paired A B`` compares two arms on the same seeds. Each arm is a text of whitespace-separated
parts: NAME=VALUE settings as ``zenrl sweep --set`` takes them, one value each (``"ent_coef=0.0"``,
``"hidden=128,128 actor_lr=1e-3"``), and at most one part without ``=``, the python of another install
of zenrl (a venv built from a git worktree of another commit, as bench/ab.py takes), which then runs
that arm; ``""`` is this install at its defaults. Settings are checked against this install's. Every
run is ``PYTHON -m zenrl train`` in its own process, one at a time, the arms interleaved seed by seed
(A then B, B then A on the next seed) so that the machine's drift hits both alike. Screen with
``--mode inprocess``: an in-process run repeats exactly from its seed, so the two runs of a seed differ
only by the change; confirm in processes mode before a default changes. The report (OUT/paired.md;
for each algorithm, OUT/ALGO/paired.csv, and table.md and curves_*.png of both arms, whose runs are
under OUT/ALGO/runs) gives each seed's results and B - A, and over seeds: IQM(B) - IQM(A) of the greedy
evaluation with a paired bootstrap 95% interval (the seeds resampled as pairs), the median of the
per-seed differences of the wall seconds and env steps to solve (over the seeds both arms solved) with
its bootstrap interval, on how many seeds B did better, and each arm's stalled runs. A difference
whose interval holds 0 is not one these seeds can tell from noise.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pandas as pd

from bench.ab import train_summary
from bench.rlstats import BOOTSTRAP_SEED, RESAMPLES, interval, iqm, median, paired_interval, wilson
from zenrl.algos import ConfigError
from zenrl.grids import write_report
from zenrl.launch.grid import run_grid
from zenrl.launch.grid_files import keep_aside
from zenrl.launch.grid_settings import Setting, compare_settings, run_dir_of, sweep_settings
from zenrl.launch.grid_tables import markdown_table, text_table, whole
from zenrl.launch.seeds import SEEDS_HELP, parse_seeds

# With fewer seeds a bootstrap interval is about the range of the differences: with 3, an interval of the
# median leaves out 0 once in four comparisons of an arm with itself
PAIRED_SEEDS = 10
# Agarwal et al. 2021: fewer than 20 runs cannot tell differences of a few points on one task
QUALITY_SEEDS = 20
# Greedy episodes a run is evaluated on: at Acrobot's spread (a std of about 20 per episode) 500 give a
# standard error of about 0.9, against 1.9 with the 100 of a run's default
EVAL_EPISODES = 500
# (summary field, what the report calls it, whether more is better)
PAIRED_METRICS = (("eval_mean", "greedy eval", True), ("solved_wall_s", "wall s to solve", False),
                  ("solved_env_steps", "env steps to solve", False))


class MedianDifference(NamedTuple):
    n: int  # seeds
    median: float | None  # of the differences; None without any
    low: float | None  # the bootstrap interval of the median
    high: float | None


def median_difference(differences, resamples: int = RESAMPLES, seed: int = BOOTSTRAP_SEED,
                      level: float = 0.95) -> MedianDifference:
    """The median of per-seed differences and its percentile bootstrap interval: the seeds resampled
    with replacement ``resamples`` times, the interval the central ``level`` of the resamples' medians."""
    return MedianDifference(len(differences), *interval(differences, median, level, resamples, seed))


def stalled(run: dict) -> bool | None:
    """A run whose greedy policy ran into the time limit on any of its evaluation episodes; None for a run
    whose install does not count those episodes (an older zenrl, as a paired arm may run)."""
    timeouts = run.get("eval_timeouts")
    return None if timeouts is None else bool(timeouts)


def stall_count(runs) -> str:
    """'K/N (rate and Wilson 95%)' over the runs that count their timeouts, or why there is none."""
    known = [s for s in map(stalled, runs) if s is not None]
    if not known:
        return "not counted by this install"
    return f"{sum(known)}/{len(known)} ({wilson(sum(known), len(known)).text(2)})"


def quality_row(name: str, runs: list[dict]) -> dict:
    """One row of the quality table: the runs' greedy evaluations as an IQM and a median, each with its
    bootstrap interval, the stall rate with its Wilson interval, the worst run, and what solving took."""
    evals = [r["eval_mean"] for r in runs if r["eval_mean"] is not None]
    solved = [r for r in runs if r["solved"]]
    return {
        "setting": name, "runs": len(runs), "solved": f"{len(solved)}/{len(runs)}",
        "eval IQM (95%)": interval(evals, iqm).text(), "eval median (95%)": interval(evals, median).text(),
        "stalled runs (95%)": stall_count(runs) if runs else "",
        "worst run": min(evals) if evals else None,
        "median wall s to solve": float(np.median([r["solved_wall_s"] for r in solved])) if solved else None,
        "median env steps to solve": whole(float(np.median([r["solved_env_steps"] for r in solved])))
        if solved else None,
    }


class Arm(NamedTuple):
    label: str  # "A" or "B"
    text: str  # as given
    python: str  # the interpreter that runs it
    setting: Setting  # its settings of the algorithm; its name is "<algo> <label>"

    def describe(self) -> str:
        settings = " ".join(part for part in self.text.split() if "=" in part)
        return f"{settings or 'defaults'}, by {self.python}"

    def flags(self) -> list[str]:
        """The arm's settings as ``zenrl train`` flags."""
        flags = []
        for name, value in self.setting.overrides.items():
            flag = name.replace("_", "-")
            if isinstance(value, bool):
                flags.append(f"--{'' if value else 'no-'}{flag}")
            else:
                flags += [f"--{flag}", ",".join(map(str, value)) if isinstance(value, tuple) else str(value)]
        return flags


def parse_arm(label: str, text: str, algo: str) -> Arm:
    """An arm of ``--paired``: NAME=VALUE settings (checked as ``zenrl sweep --set`` checks them, one value
    each) and at most one interpreter path."""
    settings = [part for part in text.split() if "=" in part]
    pythons = [part for part in text.split() if "=" not in part]
    if len(pythons) > 1:
        raise ConfigError(f"--paired {label} {text!r}: names {len(pythons)} interpreters ({', '.join(pythons)}); "
                          "give at most one, the python of the install that runs this arm")
    python = pythons[0] if pythons else sys.executable
    if not (os.path.isfile(python) and os.access(python, os.X_OK)):
        raise ConfigError(f"--paired {label}: {python!r} is neither NAME=VALUE nor an executable python")
    overrides = {}
    if settings:
        try:
            swept = sweep_settings(algo, settings)
        except ConfigError as e:
            raise ConfigError(f"--paired {label}: {e}") from None
        if len(swept) > 1:
            raise ConfigError(f"--paired {label} {text!r}: one value per setting (this names {len(swept)} "
                              "combinations)")
        overrides = swept[0].overrides
    return Arm(label, text, python, Setting(f"{algo} {label}", algo, overrides))


def paired_out_check(out: Path, arms: dict[str, list[Arm]], common: list[str]) -> None:
    """OUT/paired.json records what OUT's runs are of, so that a rerun picks up only runs of the same arms."""
    record = {"arms": {algo: {arm.label: {"text": arm.text, "python": arm.python, "flags": arm.flags()}
                              for arm in pair} for algo, pair in arms.items()}, "common": common}
    path = out / "paired.json"
    if path.exists():
        held = json.loads(path.read_text())
        if held != record:
            raise ConfigError(f"{out} holds a paired benchmark of other arms or flags ({path}); give a fresh --out")
        return
    out.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(record, indent=1) + "\n")


def run_pair(arm: Arm, seed: int, run_dir: Path, common: list[str], timeout_s: float) -> dict:
    """The arm's run of ``seed``, or its summary if it has finished already. A run that was stopped before
    its end is moved aside (kept) and run again."""
    summary_path = run_dir / "summary.json"
    if summary_path.exists() and json.loads(summary_path.read_text()).get("stopped_by") is None:
        return json.loads(summary_path.read_text())
    if run_dir.exists():
        print(f"{run_dir} was stopped before its end: kept as {keep_aside(run_dir).name}, run again", flush=True)
    flags = ["--algo", arm.setting.algo, "--seed", str(seed), *common, *arm.flags()]
    return train_summary(arm.python, flags, run_dir, timeout_s)


def paired_rows(a_runs: dict[int, dict], b_runs: dict[int, dict]) -> tuple[list[dict], list[dict]]:
    """The per-seed table (each metric of A, of B and B - A) and the summary, one row per metric: the
    greedy evaluation as IQM(B) - IQM(A), time and steps to solve as the median of the per-seed
    differences (over the seeds both arms solved), each with its paired bootstrap interval, and the
    stalled runs of each arm."""
    seeds = sorted(a_runs)
    per_seed = []
    for seed in seeds:
        row: dict = {"seed": seed}
        for field, name, _ in PAIRED_METRICS:
            a, b = a_runs[seed][field], b_runs[seed][field]
            row.update({f"A {name}": a, f"B {name}": b,
                        f"B - A {name}": None if a is None or b is None else b - a})
        row.update({"A stalled": stalled(a_runs[seed]), "B stalled": stalled(b_runs[seed])})
        per_seed.append(row)
    summary = []
    for field, name, more_is_better in PAIRED_METRICS:
        both = [seed for seed in seeds if a_runs[seed][field] is not None and b_runs[seed][field] is not None]
        a = [a_runs[seed][field] for seed in both]
        b = [b_runs[seed][field] for seed in both]
        if field == "eval_mean":
            statistic, a_value, b_value = "IQM(B) - IQM(A)", iqm(a) if a else None, iqm(b) if b else None
            difference = paired_interval(a, b, iqm)
        else:
            statistic = "median of B - A"
            a_value, b_value = (float(np.median(a)), float(np.median(b))) if a else (None, None)
            difference = interval(np.subtract(b, a), median)
        better = sum((y > x) if more_is_better else (y < x) for x, y in zip(a, b))
        count = whole if field == "solved_env_steps" else (lambda x: x)  # a median of counts is a count
        summary.append({
            "metric": name, "statistic": statistic, "seeds": f"{len(both)}/{len(seeds)}",
            "A": count(a_value), "B": count(b_value), "B - A": count(difference.value),
            "95% low": count(difference.low), "95% high": count(difference.high), "B better": f"{better}/{len(both)}"})
    both_counted = [s for s in seeds if stalled(a_runs[s]) is not None and stalled(b_runs[s]) is not None]
    summary.append({"metric": "stalled runs", "statistic": "runs (Wilson 95%)", "seeds": f"{len(seeds)}/{len(seeds)}",
                    "A": stall_count(a_runs.values()), "B": stall_count(b_runs.values()),
                    "B - A": (sum(map(stalled, (b_runs[s] for s in both_counted)))
                              - sum(map(stalled, (a_runs[s] for s in both_counted)))) if both_counted else None,
                    "95% low": None, "95% high": None,
                    "B better": f"{sum(stalled(a_runs[s]) and not stalled(b_runs[s]) for s in both_counted)}"
                                f"/{len(both_counted)}"})
    return per_seed, summary


def run_paired(args: argparse.Namespace) -> None:
    out = Path(args.out)
    algos = [a.strip() for a in args.algos.split(",") if a.strip()]
    compare_settings(algos)  # refuses an unknown or repeated algorithm
    arms = {algo: [parse_arm(label, text, algo) for label, text in zip("AB", args.paired)] for algo in algos}
    common = ["--mode", args.mode, "--actors", str(args.actors), "--eval-episodes", str(args.eval_episodes)]
    common += ["--stop-when-solved"] if args.stop_when_solved else []
    paired_out_check(out, arms, common)
    for algo, pair in arms.items():
        print(f"{algo}: A = {pair[0].describe()}; B = {pair[1].describe()}; seeds {','.join(map(str, args.seeds))}",
              flush=True)
    lines = []
    for algo, pair in arms.items():
        algo_out = out / algo
        runs: dict[str, dict[int, dict]] = {"A": {}, "B": {}}
        for i, seed in enumerate(args.seeds):
            for arm in (pair if i % 2 == 0 else pair[::-1]):
                summary = run_pair(arm, seed, run_dir_of(algo_out, arm.setting, seed), common, args.timeout)
                runs[arm.label][seed] = {**summary, "setting": arm.setting.name}
                solved = f"solved at {summary['solved_env_steps']:,} steps" if summary["solved"] else "not solved"
                evaluated = "" if summary["eval_mean"] is None else f", greedy eval {summary['eval_mean']:.1f}"
                print(f"{algo} {arm.label} seed {seed}: {solved}{evaluated}", flush=True)
        per_seed, summary = paired_rows(runs["A"], runs["B"])
        # both arms' own table and curves, as the unpaired benchmark writes them
        write_report([arm.setting for arm in pair], [*runs["A"].values(), *runs["B"].values()], algo_out)
        pd.DataFrame(per_seed).to_csv(algo_out / "paired.csv", index=False)
        head = (f"## {algo}: B - A over seeds {','.join(map(str, args.seeds))}\n\n"
                f"A: {pair[0].describe()}  \nB: {pair[1].describe()}  \n"
                f"flags of both: `{' '.join(common)}`; seeds solved: A "
                f"{sum(r['solved'] for r in runs['A'].values())}/{len(args.seeds)}, B "
                f"{sum(r['solved'] for r in runs['B'].values())}/{len(args.seeds)}; bootstrap: {RESAMPLES:,} "
                f"resamples of the seeds, RNG seed {BOOTSTRAP_SEED}\n\n"
                + (f"**Only {len(args.seeds)} seeds**: an interval of fewer than {PAIRED_SEEDS} is about the range of "
                   "the differences, and leaves out 0 more often than 5% of the time when there is no "
                   "difference (a quarter of the time with 3 seeds).\n\n" if len(args.seeds) < PAIRED_SEEDS else ""))
        lines.append(head + markdown_table(pd.DataFrame(summary, dtype=object)) + "\n"
                     + markdown_table(pd.DataFrame(per_seed, dtype=object)))
        print()
        plain = head.replace("`", "").replace("**", "").replace("  \n", "\n")
        print(plain + text_table(pd.DataFrame(summary, dtype=object)))
        print()
        print(text_table(pd.DataFrame(per_seed, dtype=object)))
    (out / "paired.md").write_text("\n".join(lines))
    print(f"\nreport in {out / 'paired.md'} (and {', '.join(f'{a}/paired.csv' for a in algos)})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algos", default="dqn,reinforce,ac,ppo")
    parser.add_argument("--eval-episodes", type=int, default=EVAL_EPISODES,
                        help="greedy episodes each run's policy is evaluated on at its end")
    parser.add_argument("--seeds", default=None,
                        help=f"{SEEDS_HELP} (choose defaults on some, report on others); default {QUALITY_SEEDS}, "
                             f"or {PAIRED_SEEDS} with --paired")
    parser.add_argument("--actors", type=int, default=1, help="actor processes of every run (the only setting "
                                                                "changed from the defaults)")
    parser.add_argument("--mode", default="processes", choices=("processes", "inprocess"))
    parser.add_argument("--out", default=None, help="default bench/results, or bench/paired with --paired")
    parser.add_argument("--stop-when-solved", action="store_true",
                        help="stop each run once solved instead of training its whole budget")
    parser.add_argument("--paired", nargs=2, metavar=("A", "B"),
                        help="compare arm B with arm A on the same seeds: each NAME=VALUE settings and/or the python "
                             "of another install, '' for this install's defaults")
    parser.add_argument("--timeout", type=float, default=3600.0, help="with --paired, seconds one run may take")
    args = parser.parse_args()
    args.seeds_text = args.seeds or str(PAIRED_SEEDS if args.paired else QUALITY_SEEDS)
    try:
        args.seeds = parse_seeds(args.seeds_text)
    except argparse.ArgumentTypeError as e:
        parser.error(f"--seeds: {e}")
    if args.actors < 1:
        parser.error(f"--actors must be > 0, got {args.actors}")
    if args.paired:
        args.out = args.out or "bench/paired"
        try:
            run_paired(args)
        except (ConfigError, RuntimeError) as e:
            parser.exit(2, f"quality.py: {e}\n")
        return
    out = Path(args.out or "bench/results")
    out.mkdir(parents=True, exist_ok=True)
    settings = compare_settings(args.algos.split(","))
    overrides = {"eval_episodes": args.eval_episodes, **({"actors": args.actors} if args.actors != 1 else {})}
    settings = [setting._replace(name=f"{setting.name} x{args.actors}" if args.actors != 1 else setting.name,
                                 overrides=overrides) for setting in settings]
    runs = run_grid(settings, args.seeds, out, mode=args.mode, stop_when_solved=args.stop_when_solved)
    write_report(settings, runs, out)
    table = pd.DataFrame([quality_row(setting.name, [r for r in runs if r["setting"] == setting.name])
                          for setting in settings], dtype=object)
    (out / "quality.md").write_text(quality_head(args) + markdown_table(table))
    table.to_csv(out / "quality.csv", index=False)
    print()
    print(quality_head(args).replace("`", ""))
    print(text_table(table.rename(columns={"setting": "algorithm"})))
    if len(args.seeds) < QUALITY_SEEDS:
        print(f"\nOnly {len(args.seeds)} seeds: claims need {QUALITY_SEEDS} or more (Agarwal et al. 2021)")


def quality_head(args: argparse.Namespace) -> str:
    return (f"Seeds {','.join(map(str, args.seeds))}, mode {args.mode}, {args.actors} actor(s), "
            f"{'to the solve' if args.stop_when_solved else 'whole budgets'}, {args.eval_episodes} greedy "
            f"episodes a run. IQM: the mean of the middle half of the runs; intervals: percentile bootstrap "
            f"over runs ({RESAMPLES:,} resamples, RNG seed {BOOTSTRAP_SEED}); a run stalls when any of its "
            f"greedy episodes runs into the time limit. Command: `python -m bench.quality "
            f"--algos {args.algos} --seeds {args.seeds_text} --mode {args.mode} --actors {args.actors}`\n\n")


if __name__ == "__main__":
    main()
