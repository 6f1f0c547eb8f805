"""A long run, watched for anything that grows without bound.

    python -m bench.soak [--minutes 30] [--algo ppo] [--actors 4] [--kill-every 180] [--sample-every 30]
                         [--out bench/results/soak]

Trains ``zenrl train --algo ALGO --actors N`` (processes mode, a budget it never reaches) for
``--minutes``, SIGKILLs one actor process every ``--kill-every`` seconds (the supervisor restarts it),
and every ``--sample-every`` seconds records, for the supervisor, the learner and every actor: resident
memory (RSS) and open file descriptors; the run's liveliness tokens; metrics.csv's size; and the
learner's inbox (chunks waiting, chunks dropped) from its own metrics. At the end it stops the run
with SIGINT, prints the samples as a table and the growth of each quantity between the first
sample after warm-up and the last (per hour), and writes soak.csv. A killed actor's successor is a
new process: actors are reported in pid order, so a restarted one is the last column.
"""
from __future__ import annotations

import argparse
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd

from zenrl.launch.watch import metrics_messages
from zenrl.learner.run_files import read_json
from zenrl.protocol import keys_for
from zenrl.protocol.session import open_client

WARM_UP_S = 120.0  # imports, the first updates and the replay buffer or batches filling


def children(pid: int) -> list[int]:
    """Every descendant of ``pid`` (from /proc)."""
    found, frontier = [], [pid]
    while frontier:
        parent = frontier.pop()
        for task in Path(f"/proc/{parent}/task").glob("*"):
            try:
                kids = [int(k) for k in (task / "children").read_text().split()]
            except OSError:
                continue
            found += kids
            frontier += kids
    return found


def is_zenrl_child(pid: int) -> bool:
    """A learner or actor interpreter (``zenrl.launch.child``)."""
    try:
        return b"zenrl.launch.child" in Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return False


def roles(supervisor: int) -> dict[str, int]:
    """name -> pid of the supervisor, its learner and its actors. The learner's interpreter is started
    first, so it has the lowest pid of the children; the actors follow in pid order (a restarted actor,
    being newest, comes last)."""
    kids = sorted(pid for pid in children(supervisor) if is_zenrl_child(pid))
    return {"supervisor": supervisor, **({"learner": kids[0]} if kids else {}),
            **{f"actor{i}": pid for i, pid in enumerate(kids[1:])}}


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return 0.0


def open_fds(pid: int) -> int:
    return len(os.listdir(f"/proc/{pid}/fd"))


def tokens(session, run_id: str) -> int:
    replies = session.liveliness().get(f"{keys_for(run_id).prefix}/alive/**", timeout=2.0)
    return sum(1 for reply in replies if reply.ok is not None)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--minutes", type=float, default=30.0)
    parser.add_argument("--algo", default="ppo")
    parser.add_argument("--actors", type=int, default=4)
    parser.add_argument("--kill-every", type=float, default=180.0, help="seconds between actor kills (0: none)")
    parser.add_argument("--sample-every", type=float, default=30.0)
    parser.add_argument("--out", default="bench/results/soak")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    run_dir = out / f"run-{time.strftime('%Y%m%d-%H%M%S')}"
    command = [sys.executable, "-m", "zenrl", "train", "--algo", args.algo, "--actors", str(args.actors),
               "--steps", str(10**11), "--progress-every", "0", "--eval-episodes", "5", "--run-dir", str(run_dir)]
    train = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not (run_dir / "endpoint.txt").exists():
        if train.poll() is not None or time.monotonic() > deadline:
            sys.exit(f"soak: the run did not start ({train.stderr.read() if train.poll() is not None else 'timeout'})")
        time.sleep(0.5)
    run_id = read_json(run_dir / "config.json")["run_id"]
    endpoint = (run_dir / "endpoint.txt").read_text().strip()
    rows, rng = [], random.Random(0)
    started = time.monotonic()
    next_kill = started + args.kill_every if args.kill_every else float("inf")
    kills = 0
    with open_client([endpoint], wait_s=30) as session:
        learner_values: dict[str, float] = {}
        stream = metrics_messages(session, run_id, duration_s=None)
        while time.monotonic() - started < args.minutes * 60 and train.poll() is None:
            sample_at = time.monotonic() + args.sample_every
            while time.monotonic() < sample_at:  # the learner's newest metrics, meanwhile
                message = next(stream)
                if message.role == "learner":
                    learner_values = message.values
                if time.monotonic() >= next_kill:
                    actors = [pid for name, pid in roles(train.pid).items() if name.startswith("actor")]
                    if actors:
                        os.kill(rng.choice(actors), signal.SIGKILL)
                        kills += 1
                    next_kill += args.kill_every
            row = {"minute": (time.monotonic() - started) / 60, "kills": kills,
                   "tokens": tokens(session, run_id),
                   "metrics_csv_kb": (run_dir / "metrics.csv").stat().st_size / 1024,
                   "inbox_chunks": learner_values.get("inbox_chunks", float("nan")),
                   "queue_dropped": learner_values.get("queue_dropped", float("nan")),
                   "env_steps": learner_values.get("env_steps", float("nan"))}
            for name, pid in roles(train.pid).items():
                try:
                    row[f"{name}_rss_mb"], row[f"{name}_fds"] = rss_mb(pid), open_fds(pid)
                except OSError:  # it exited between the listing and the reading
                    pass
            rows.append(row)
            print(" | ".join(f"{k} {v:,.1f}" if isinstance(v, float) else f"{k} {v}" for k, v in row.items()),
                  flush=True)
    train.send_signal(signal.SIGINT)
    try:
        train.wait(timeout=120)
    except subprocess.TimeoutExpired:
        train.kill()
    table = pd.DataFrame(rows)
    table.to_csv(out / "soak.csv", index=False)
    settled = table[table["minute"] >= WARM_UP_S / 60]
    if len(settled) >= 2:
        first, last = settled.iloc[0], settled.iloc[-1]
        hours = (last["minute"] - first["minute"]) / 60
        print(f"\ngrowth per hour, from minute {first['minute']:.1f} to {last['minute']:.1f} "
              f"({kills} actor kills):")
        for column in table.columns:
            if column in ("minute", "kills", "env_steps"):
                continue
            print(f"  {column:>22}: {first[column]:>10,.1f} -> {last[column]:>10,.1f}  "
                  f"({(last[column] - first[column]) / hours:+,.1f} per hour)")
    print(f"soak: samples in {out / 'soak.csv'}; the run in {run_dir}")


if __name__ == "__main__":
    main()
