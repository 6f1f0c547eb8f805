"""The tables of a grid's report: one row per setting (seeds solved, medians over seeds of what it took and
of the greedy evaluation, the worst seed), printed in the terminal and written as table.md and
table.csv, and every run's summary as runs.csv.
"""
from __future__ import annotations

import statistics
from pathlib import Path

import numpy as np
import pandas as pd

from .grid_settings import Setting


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


def write_tables(settings: list[Setting], runs: list[dict], out_dir: Path) -> pd.DataFrame:
    """table.csv, table.md (one row per setting) and runs.csv (every run's summary) in ``out_dir``; returns
    the table."""
    out_dir = Path(out_dir)
    table = pd.DataFrame([summarise(s.name, [r for r in runs if r["setting"] == s.name]) for s in settings],
                         dtype=object)  # a count stays an int beside a setting that never solved
    table.to_csv(out_dir / "table.csv", index=False)
    (out_dir / "table.md").write_text(markdown_table(table))
    runs_frame = pd.DataFrame(runs).drop(columns=["rejected", "actors_seen"], errors="ignore")
    runs_frame.sort_values(["setting", "seed"]).to_csv(out_dir / "runs.csv", index=False)
    return table
