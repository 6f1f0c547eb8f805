"""What a finished run prints: a short result block (solved or not and when, the greedy evaluation,
the run directory and the commands that look at it), or, with ``--json``, the whole summary.
"""
from __future__ import annotations

import json
import shlex


def result_lines(summary: dict, commands: bool = True) -> list[str]:
    """The result block. ``commands`` adds the ``zenrl`` commands that look at the run (a caller in
    Python has the returned ``Run`` instead)."""
    solved = (f"solved at {summary['solved_wall_s']:.1f} s, {summary['solved_env_steps']:,} env steps"
              if summary["solved"] else "not solved")
    actors = f"{summary['actors']} actor{'s' if summary['actors'] != 1 else ''}"
    lines = [f"zenrl: {summary['algo']} on {summary['env_id']}, seed {summary['seed']}: {solved}"]
    if summary["eval_episodes"]:
        lines.append(f"  greedy evaluation  {summary['eval_mean']:.1f} +/- {summary['eval_std']:.1f} over "
                     f"{summary['eval_episodes']} episodes")
    lines.append(f"  trained            {summary['env_steps']:,} env steps in {summary['wall_s']:.1f} s "
                 f"({summary['env_steps_per_s']:,.0f} steps/s), {actors}, {summary['mode']} mode")
    if summary.get("stopped_by"):
        lines.append(f"  stopped by         {summary['stopped_by']}")
    run_dir = summary["run_dir"]
    lines.append(f"  run directory      {run_dir}")
    if commands:
        quoted = shlex.quote(run_dir)  # a command that can be pasted, whatever the directory's name
        looks = [(f"zenrl plot {quoted}", "curves, value and policy maps"),
                 (f"zenrl eval {quoted}", "the greedy policy, again"),
                 (f"zenrl render {quoted}", "an episode, animated")]
        width = max(len(command) for command, _ in looks)
        lines += [f"  {'look at it' if i == 0 else '':<19}{command:<{width}}  ({what})"
                  for i, (command, what) in enumerate(looks)]
        lines.append(f"  full summary       {run_dir}/summary.json (zenrl train --json prints it)")
    return lines


def print_result(summary: dict, commands: bool = True, as_json: bool = False) -> None:
    """The result block, or with ``as_json`` the whole summary as one JSON document."""
    text = json.dumps(summary, indent=2) if as_json else "\n".join(result_lines(summary, commands))
    print(text, flush=True)
