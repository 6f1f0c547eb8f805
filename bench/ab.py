"""Two installs of zenrl side by side: end-to-end steps/s and time to solve, interleaved in one run.

    python -m bench.ab --before /tmp/old/.venv/bin/python --after .venv/bin/python [--rounds 3] [--only actor-critic]

Each interpreter is a virtual environment with its own zenrl installed (for example a git worktree of
an older commit). In every round each measurement runs once per interpreter, the order alternating
between rounds, so machine noise hits both alike. A measurement is a ``zenrl train`` command; its
number is read from the run's summary.json:

* PPO and actor-critic end to end: defaults, processes mode, ``--steps`` env steps, ``env_steps_per_s``;
* PPO, DQN and actor-critic time to solve: defaults, processes mode, ``--stop-when-solved``,
  ``solved_wall_s``.

``--only TEXT`` keeps the measurements whose name holds TEXT, in any case. The table gives each side's median and
the median of the per-round ratios after / before.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import tempfile
from pathlib import Path

MEASUREMENTS = {  # name -> (zenrl train flags, summary field)
    "PPO end to end, env steps/s": (["--algo", "ppo"], "env_steps_per_s"),
    "PPO time to solve, s": (["--algo", "ppo", "--stop-when-solved"], "solved_wall_s"),
    "DQN time to solve, s": (["--algo", "dqn", "--stop-when-solved"], "solved_wall_s"),
    "actor-critic end to end, env steps/s": (["--algo", "ac"], "env_steps_per_s"),
    "actor-critic time to solve, s": (["--algo", "ac", "--stop-when-solved"], "solved_wall_s"),
}
STOP_GRACE_S = 120.0  # a run stopped at its timeout has this long to write its checkpoint and summary


def train_command(python: str, flags: list[str], run_dir: Path) -> list[str]:
    """``zenrl train`` with ``flags`` by the install of ``python``, quiet, into ``run_dir``."""
    return [python, "-m", "zenrl", "train", *flags, "--progress-every", "0", "--run-dir", str(run_dir)]


def train_summary(python: str, flags: list[str], run_dir: Path, timeout_s: float) -> dict:
    """One ``zenrl train`` run by the install of ``python``; its summary.json. A run past ``timeout_s``
    is stopped as Ctrl-C would (SIGTERM: its checkpoint and summary are written) and is an error.

    The run starts in the folder of ``run_dir``: ``python -m`` puts its current directory first on
    ``sys.path``, where the zenrl/ folder of the source tree this runs from would shadow the install of
    ``python``. A relative ``python`` is made absolute for that (not resolved: a venv's python is a link
    to the base interpreter)."""
    python = os.path.abspath(python) if os.sep in python else python
    run_dir = Path(run_dir).absolute()
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    command = train_command(python, flags, run_dir)
    with subprocess.Popen(command, cwd=run_dir.parent, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                          text=True) as process:
        try:
            _, stderr = process.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            process.terminate()
            try:
                process.communicate(timeout=STOP_GRACE_S)
            except subprocess.TimeoutExpired:
                process.kill()
                process.communicate()
            raise RuntimeError(f"{' '.join(command)}: still running after {timeout_s:g} s, stopped") from None
    if process.returncode != 0:
        raise RuntimeError(f"{' '.join(command)} exited {process.returncode}: {stderr[-2000:]}")
    return json.loads((run_dir / "summary.json").read_text())


def measure(python: str, flags: list[str], field: str, seed: int, steps: int | None, timeout_s: float) -> float:
    with tempfile.TemporaryDirectory(prefix="zenrl-ab-") as tmp:
        budget = ["--steps", str(steps)] if steps is not None else []
        flags = [*flags, *budget, "--seed", str(seed), "--eval-episodes", "0"]
        value = train_summary(python, flags, Path(tmp) / "run", timeout_s)[field]
        if value is None:
            raise RuntimeError(f"{' '.join(train_command(python, flags, Path(tmp) / 'run'))}: no {field} in its "
                               "summary (not solved?)")
        return float(value)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--before", required=True, help="the python of the install to compare against")
    parser.add_argument("--after", required=True, help="the python of the install under test")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=500_000, help="the budget of each end-to-end run")
    parser.add_argument("--only", default="", help="measure only those whose name holds this text")
    parser.add_argument("--timeout", type=float, default=600.0, help="seconds one measurement may take")
    args = parser.parse_args()
    measurements = {name: m for name, m in MEASUREMENTS.items() if args.only.lower() in name.lower()}
    if not measurements:
        parser.error(f"--only {args.only!r} matches none of: {'; '.join(MEASUREMENTS)}")

    sides = {"before": args.before, "after": args.after}
    values: dict[str, dict[str, list[float]]] = {name: {"before": [], "after": []} for name in measurements}
    for round_ in range(args.rounds):
        order = ("before", "after") if round_ % 2 == 0 else ("after", "before")
        for name, (flags, field) in measurements.items():
            steps = args.steps if field == "env_steps_per_s" else None
            for side in order:
                value = measure(sides[side], flags, field, args.seed, steps, args.timeout)
                values[name][side].append(value)
                print(f"round {round_ + 1}: {name} [{side}] {value:,.2f}", flush=True)

    width = max(map(len, values))
    print(f"\n{'what':<{width}} {'before (median)':>16} {'after (median)':>15} {'after / before':>15} {'n':>3}")
    print("-" * (width + 53))
    for name, by_side in values.items():
        ratios = [a / b for a, b in zip(by_side["after"], by_side["before"])]
        before, after = statistics.median(by_side["before"]), statistics.median(by_side["after"])
        print(f"{name:<{width}} {before:>16,.2f} {after:>15,.2f} {statistics.median(ratios):>14.3f}x {len(ratios):>3}")
    print(f"(seed {args.seed}; ratios are per round, their median shown)")


if __name__ == "__main__":
    main()
