"""What a finished run prints: one line with the result (solved or not, the greedy evaluation, steps
and time), and for the command line the whole summary as JSON after it.
"""
from __future__ import annotations

import json


def print_result(summary: dict) -> None:
    """One line: solved or not, the greedy evaluation, steps and time."""
    solved = (f"solved at {summary['solved_wall_s']:.1f} s / {summary['solved_env_steps']:,} env steps"
              if summary["solved"] else "not solved")
    evaluation = (f"greedy eval {summary['eval_mean']:.1f} +/- {summary['eval_std']:.1f} over "
                  f"{summary['eval_episodes']} episodes" if summary["eval_episodes"] else "no evaluation")
    print(f"[{summary['algo']}] {summary['env_id']} seed {summary['seed']} ({summary['mode']}): {solved}; "
          f"{evaluation}; {summary['env_steps']:,} env steps in {summary['wall_s']:.1f} s "
          f"({summary['env_steps_per_s']:,.0f}/s)", flush=True)


def print_summary(summary: dict) -> None:
    print_result(summary)
    print(json.dumps(summary, indent=2), flush=True)
