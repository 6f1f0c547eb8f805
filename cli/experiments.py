"""What ``zenrl compare`` and ``zenrl sweep`` do with their flags: the grid and its report
(``zenrl.grids.run_report``), then the table in the terminal."""
from __future__ import annotations

import argparse
from pathlib import Path

from zenrl.grids import run_report
from zenrl.launch.grid_settings import compare_settings, default_out, seed_list, sweep_settings
from zenrl.launch.grid_tables import text_table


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
