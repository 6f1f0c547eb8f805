"""How long the ``zenrl`` command keeps its user waiting: its help, its version, and a PPO run to its solve.

    python -m bench.startup [--runs 10] [--seeds 10]                                # this install
    python -m bench.startup --before /tmp/before/.venv/bin/python [--after .venv/bin/python]

Each measurement is the wall time of one command, ``python -m zenrl ...`` (what the installed ``zenrl``
script runs), from its start to its exit, which comes right after it prints its result:

* ``zenrl --help``, ``zenrl --version`` and ``zenrl train --help``, ``--runs`` times each;
* ``zenrl train --algo ppo --stop-when-solved --seed S`` for seeds 0 .. ``--seeds`` - 1, with its defaults
  otherwise (processes mode, one actor, the final evaluation) and a run directory in a temporary folder.
  Beside the wait, the table gives the training time the run's summary.json reports (``wall_s``) and
  the rest of the wait: starting the interpreters, the final evaluation and save, printing the result;
* for reference, ``import torch`` in that interpreter (the learner and each actor pay it).

With ``--before``, every measurement runs once per interpreter in turn, the order alternating, so machine
noise hits both alike (as bench/ab.py does), and the table adds the median of the per-pair ratios.
An interpreter is a virtual environment with its own zenrl installed, for example one of a git worktree
of the commit before (``git worktree add /tmp/before <commit>``, then ``python -m venv /tmp/before/.venv``
and ``/tmp/before/.venv/bin/pip install -e /tmp/before``).

The numbers mean something on a quiet machine only: the load average is printed before and after, and
the table says so when it was 1.0 or more.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HELP_COMMANDS = {"zenrl --help": ["--help"], "zenrl --version": ["--version"],
                 "zenrl train --help": ["train", "--help"]}
IMPORTS = {"import torch": "import torch"}
TRAIN = "zenrl train --algo ppo --stop-when-solved, wait"


def timed(command: list[str], cwd: str, timeout_s: float) -> float:
    """Seconds from the start of ``command`` to its exit; RuntimeError when it fails."""
    start = time.perf_counter()
    done = subprocess.run(command, cwd=cwd, capture_output=True, text=True, timeout=timeout_s)
    elapsed = time.perf_counter() - start
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(command)} exited {done.returncode}: {done.stderr[-2000:]}")
    return elapsed


def train_wait(python: str, seed: int, cwd: str, timeout_s: float) -> tuple[float, float]:
    """(the wait, the training time of its summary) of one PPO run to its solve."""
    with tempfile.TemporaryDirectory(prefix="zenrl-startup-", dir=cwd) as tmp:
        run_dir = Path(tmp) / "run"
        wait = timed([python, "-m", "zenrl", "train", "--algo", "ppo", "--stop-when-solved", "--seed", str(seed),
                      "--run-dir", str(run_dir)], cwd, timeout_s)
        summary = json.loads((run_dir / "summary.json").read_text())
        if not summary.get("solved"):
            raise RuntimeError(f"seed {seed}: the run did not solve within its budget")
        return wait, float(summary["wall_s"])


def load_average() -> str:
    """The 1, 5 and 15 minute load averages, or "unknown" where the system does not say."""
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "unknown"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--after", default=sys.executable, help="the python of the install under test (default: "
                                                                "this one)")
    parser.add_argument("--before", default="", help="the python of an install to compare against, side by side")
    parser.add_argument("--runs", type=int, default=10, help="runs of each help command and import")
    parser.add_argument("--seeds", type=int, default=10, help="PPO runs to the solve, seeds 0 .. N-1 (0: none)")
    parser.add_argument("--timeout", type=float, default=600.0, help="seconds one command may take")
    args = parser.parse_args()

    # Absolute (not resolved: a venv's python is a link to the base interpreter): the commands run elsewhere
    args.after = os.path.abspath(args.after)
    sides = {"before": os.path.abspath(args.before), "after": args.after} if args.before else {"after": args.after}
    for side, python in sides.items():
        if not Path(python).exists():
            parser.error(f"--{side} {python}: no such interpreter")
    started_load = load_average()
    print(f"{platform.node()}: {os.cpu_count()} cores, {platform.processor() or platform.machine()}, "
          f"load average {started_load}", flush=True)
    values: dict[str, dict[str, list[float]]] = {}

    def record(name: str, side: str, value: float, note: str = "") -> None:
        values.setdefault(name, {s: [] for s in sides})[side].append(value)
        print(f"  {name} [{side}] {value:.3f} s{note}", flush=True)

    with tempfile.TemporaryDirectory(prefix="zenrl-startup-") as cwd:  # nothing a command writes lands here
        for round_ in range(args.runs):
            order = list(sides)[:: 1 if round_ % 2 == 0 else -1]
            for name, argv in HELP_COMMANDS.items():
                for side in order:
                    record(name, side, timed([sides[side], "-m", "zenrl", *argv], cwd, args.timeout))
        for _ in range(args.runs):
            for name, code in IMPORTS.items():  # the same torch on both sides: this install's only
                record(name, "after", timed([args.after, "-c", code], cwd, args.timeout))
        for seed in range(args.seeds):
            order = list(sides)[:: 1 if seed % 2 == 0 else -1]
            for side in order:
                wait, training = train_wait(sides[side], seed, cwd, args.timeout)
                record(TRAIN, side, wait, f" (training {training:.2f} s, seed {seed})")
                values.setdefault("  of it training (summary wall_s)", {s: [] for s in sides})[side].append(training)
                values.setdefault("  the rest", {s: [] for s in sides})[side].append(wait - training)

    print()
    header = f"{'median of N, seconds':<48}" + "".join(f"{side:>10}" for side in sides)
    print(header + (f"{'after/before':>14}" if args.before else "") + f"{'N':>5}")
    print("-" * (len(header) + (14 if args.before else 0) + 5))
    for name, by_side in values.items():
        cells = "".join(f"{statistics.median(by_side[s]):>10.3f}" if by_side[s] else f"{'':>10}" for s in sides)
        ratio = ""
        if args.before and by_side["before"] and by_side["after"]:
            ratio = f"{statistics.median(a / b for a, b in zip(by_side['after'], by_side['before'])):>13.3f}x"
        elif args.before:
            ratio = f"{'':>14}"
        print(f"{name:<48}{cells}{ratio}{len(by_side['after']):>5}")
    ended_load = load_average()
    busy = started_load == "unknown" or max(float(x) for x in f"{started_load} {ended_load}".split()) >= 1.0
    print(f"(load average {started_load} at the start, {ended_load} at the end"
          + ("; not a quiet machine: repeat these when the load average is below 1.0)" if busy else ")"))

if __name__ == "__main__":
    main()
