"""How well each algorithm learns Acrobot-v1 with its defaults, over several seeds.

    python bench/quality.py [--algos dqn,reinforce,ac,ppo] [--seeds 5] [--out bench/results]

Each run is ``zenrl train --algo A --seed S --stop-when-solved`` with every other
setting at its default, followed by the greedy evaluation over 100 episodes.
Prints one table and writes it as quality.csv and quality.md (plus every run's
summary under runs/), so a rerun can be compared line by line.
"""
from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import pandas as pd  # noqa: E402

from algos import get_algorithm  # noqa: E402
from launch.train import train  # noqa: E402


def median_or_none(values):
    values = [v for v in values if v is not None]
    return statistics.median(values) if values else None


def summarise(algo: str, runs: list[dict]) -> dict:
    solved = [r for r in runs if r["solved"]]
    worst = min(runs, key=lambda r: r["eval_mean"])
    return {
        "algorithm": algo,
        "seeds solved": f"{len(solved)}/{len(runs)}",
        "median wall s to solve": median_or_none([r["solved_wall_s"] for r in solved]),
        "median env steps to solve": median_or_none([r["solved_env_steps"] for r in solved]),
        "eval mean (median over seeds)": statistics.median(r["eval_mean"] for r in runs),
        "eval std (median over seeds)": statistics.median(r["eval_std"] for r in runs),
        "worst seed": worst["seed"],
        "worst seed eval": worst["eval_mean"],
        "worst seed solved": worst["solved"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algos", default="dqn,reinforce,ac,ppo")
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--mode", default="processes", choices=("processes", "inprocess"))
    parser.add_argument("--out", default="bench/results")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    per_run, table = [], []
    for algo in args.algos.split(","):
        runs = []
        for seed in range(args.seeds):
            cfg = get_algorithm(algo).config(seed=seed, mode=args.mode, stop_when_solved=True, progress_every=0,
                                             run_dir=str(out / "runs" / f"{algo}-seed{seed}"))
            summary = train(cfg)
            runs.append(summary)
            per_run.append(summary)
            print(f"  {algo} seed {seed}: solved={summary['solved']} at {summary['solved_wall_s']} s / "
                  f"{summary['solved_env_steps']} steps, eval {summary['eval_mean']:.1f} +/- {summary['eval_std']:.1f}",
                  flush=True)
        table.append(summarise(algo, runs))

    frame = pd.DataFrame(table)
    frame.to_csv(out / "quality.csv", index=False)
    pd.DataFrame(per_run).drop(columns=["rejected", "actors_seen"], errors="ignore").to_csv(
        out / "quality_runs.csv", index=False)
    (out / "quality.md").write_text(markdown_table(frame))
    print()
    print(frame.to_string(index=False, float_format=lambda x: f"{x:,.1f}"))


def markdown_table(frame: pd.DataFrame) -> str:
    def cell(x):
        return f"{x:,.1f}" if isinstance(x, float) else ("" if x is None else str(x))
    lines = ["| " + " | ".join(frame.columns) + " |", "|" + "---|" * len(frame.columns)]
    lines += ["| " + " | ".join(cell(x) for x in row) + " |" for row in frame.itertuples(index=False)]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
