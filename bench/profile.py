"""Where the wait of ``zenrl train --stop-when-solved`` goes, process by process, and what the learner's
update costs against its bare gradient arithmetic, measured in the same run.

    python -m bench.profile [--algos ppo,ac,dqn] [--seeds 0-2] [--out bench/results/profile] [--bare-steps 300]

For each algorithm and seed, ``python -m zenrl train --algo A --stop-when-solved --seed S`` runs with its
defaults otherwise (processes mode, one actor, the final evaluation), its run directory in a temporary
folder, with ZENRL_SPANS set: every process of the run records where its time goes (protocol/spans.py)
and writes its record as it exits. Right after, in this interpreter, the algorithm's updater built from
the run's config (the same networks, batch size and optimizer, torch's threads as the learner's) takes
--bare-steps gradient steps on random chunks, after a warm-up, timed by the same span, "gradient step".

Per algorithm it prints two tables, medians over the seeds (so their rows need not add up exactly):

the wait     From the command's launch to its exit, in the order a run goes through it. Each row is
             the time from the row before it to its own moment (a moment that came before the one
             above it counts 0 s: it was not in the way), so the rows add up to the wait. Under
             "training" and "end of run", the learner's spans in that window, each span's own seconds
             (an update's gradient steps are not in "the rest of the updates"), and what the spans
             leave of the window; under them, the actor's spans over its life, which run beside the
             learner's. Last, the start-up of the learner and the actor, which overlaps the command's.
per update   The learner's seconds of each span per update (the run's totals over its updates), their
             sum, and the bare gradient step times the gradient steps an update takes.

Written to OUT/profile.md and OUT/profile.csv (every seed's rows and the medians); the span records of
each run stay in OUT/spans/<algo>-seed<S>/ (bench.json holds this process's moments and the bare step).
Timings on a loaded machine mean little: the load average is printed before and after.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from zenrl.launch.seeds import SEEDS_HELP, parse_seeds
from zenrl.protocol import spans

ALGOS = ("ppo", "ac", "dqn", "qrdqn")  # the updaters whose gradient steps are spans
COMMAND, LEARNER, ACTOR, BENCH = "command", "learner-0", "actor-0", "bench"
TRAINING, END_OF_RUN = "training: the first weights to the solve", "end of run: checkpoint, final evaluation, summary"

# The wait, in order: (row, the process whose moment ends it, the moment). A span gives two moments,
# "<span> began" (its first start) and "<span> ended" (its last end).
CHAIN = (
    ("command: interpreter start", COMMAND, "first line"),
    ("command: imports", COMMAND, "imports done"),
    ("command: run set-up, until the learner is given its role", COMMAND, "zenrl-learner assigned"),
    ("learner: its imports, beyond that", LEARNER, "imports done"),
    ("learner: its role read, the run directory's lock taken", LEARNER, "role started"),
    ("learner: session open", LEARNER, "session open ended"),
    ("learner: set-up, until it sends its first weights", LEARNER, "broadcast began"),
    ("actor: start-up, until it adopts the first weights", ACTOR, "first weights adopted"),
    (TRAINING, LEARNER, "training done"),
    (END_OF_RUN, LEARNER, "save ended"),
    ("learner: after its summary (its session closed), until it exits", LEARNER, "exit"),
    ("command: until its children have ended", COMMAND, "children ended"),
    ("command: the result printed, until its last line", COMMAND, "exit"),
    ("command: its interpreter's exit", BENCH, "ended"),
)
LEARNER_SPANS = ("decode", "chunk bookkeeping", "gradient step", "update", "weights encode", "broadcast",
                 "metrics and files")
# The spans under a window of the wait: (process, spans, what they leave of the window, or "" beside it)
WITHIN = {
    TRAINING: ((LEARNER, LEARNER_SPANS, "learner: waiting for chunks, and outside any span"),
               (ACTOR, ("env stepping and acting", "chunk encode and publish", "waiting for the learner"), "")),
    END_OF_RUN: ((LEARNER, ("save", "final evaluation"), "learner: the rest (stopping the actors, metrics)"),),
}
LABELS = {
    "decode": "decode and validate", "chunk bookkeeping": "chunk bookkeeping (statistics, observe, credit)",
    "gradient step": "gradient steps", "update": "the rest of the updates (batching, normaliser, metrics)",
    "weights encode": "weights encode", "broadcast": "broadcast (weights, credit)",
    "metrics and files": "metrics and files (rows, live metrics, checkpoints, progress line)",
    "save": "save (checkpoint, summary)", "final evaluation": "final evaluation",
}
SUB = "· "  # the first cell of a row under another
PER_UPDATE, BARE = "the learner, per update", "bare gradient steps (timed after the run), per update"


def moments(record: dict) -> dict[str, float]:
    """A record's moments, with each span's first start and last end as "<span> began" and "<span> ended"."""
    found = dict(record.get("moments", {}))
    for name, span in record.get("spans", {}).items():
        found[f"{name} began"], found[f"{name} ended"] = span["first_start"], span["last_end"]
    return found


def own_seconds(record: dict, name: str) -> tuple[float, int]:
    span = record.get("spans", {}).get(name)
    return (span["seconds"], span["count"]) if span else (0.0, 0)


def row(part: str, seconds: float | None, count: int | None = None) -> dict:
    return {"part": part, "seconds": seconds, "count": count}


def wait_rows(records: dict[str, dict]) -> list[dict]:
    """The wait's rows (see the module's docstring) of one run's records, by process name."""
    at = {name: moments(record) for name, record in records.items()}
    start = previous = at[BENCH]["launched"]
    rows = [row("the wait: the command's launch to its exit", at[BENCH]["ended"] - start)]
    for part, process, moment in CHAIN:
        when = at.get(process, {}).get(moment)
        if when is None:
            rows.append(row(f"{part} (not recorded: in the row below)", None))
            continue
        when = max(when, previous)
        rows.append(row(part, when - previous))
        for name, span_names, rest in WITHIN.get(part, ()):
            spent = [(span, *own_seconds(records.get(name, {}), span)) for span in span_names]
            rows += [row(f"{SUB}{role_of(name)}: {LABELS.get(span, span)}", s, n) for span, s, n in spent]
            if rest:
                rows.append(row(SUB + rest, when - previous - sum(s for _, s, _ in spent)))
        previous = when
    for name in (LEARNER, ACTOR):  # their start-up overlaps the rows above
        got = at.get(name, {})
        if {"launched", "first line", "imports done"} <= got.keys():
            rows += [row(f"beside the wait, {role_of(name)}: interpreter start", got["first line"] - got["launched"]),
                     row(f"beside the wait, {role_of(name)}: imports", got["imports done"] - got["first line"])]
    return rows


def role_of(process: str) -> str:
    return process.split("-")[0]  # learner-0 -> learner


def update_rows(learner: dict, bare_step_s: float | None) -> list[dict]:
    """Seconds per update of each of the learner's spans, their sum, and the bare gradient arithmetic."""
    updates = own_seconds(learner, "update")[1]
    if not updates:
        return []
    rows = [row(LABELS[span], s / updates, n / updates) for span in LEARNER_SPANS
            for s, n in [own_seconds(learner, span)]]
    total = sum(r["seconds"] for r in rows)
    steps = own_seconds(learner, "gradient step")[1] / updates
    rows.append(row(PER_UPDATE, total, 1))
    bare = None if bare_step_s is None else bare_step_s * steps
    rows.append(row(BARE, bare, steps))
    return rows


def median_rows(runs: list[list[dict]]) -> list[dict]:
    """Each part's median over runs, in the first run's order (a part missing from a run is left out)."""
    def median(values):
        values = [v for v in values if v is not None]
        return statistics.median(values) if values else None
    by_part: dict[str, list[dict]] = {}
    for rows in runs:
        for r in rows:
            by_part.setdefault(r["part"], []).append(r)
    return [row(part, median([r["seconds"] for r in found]), median([r["count"] for r in found]))
            for part, found in by_part.items()]


def cells(rows: list[dict], scale: float, unit: str, whole: float | None) -> list[dict]:
    """The rows as strings: seconds times ``scale`` in ``unit``, the share of ``whole``, and the count."""
    def number(value, spec):
        return "" if value is None else format(value, spec)
    return [{"part": r["part"], unit: number(None if r["seconds"] is None else r["seconds"] * scale, ".3f"),
             "share": number(r["seconds"] / whole if whole and r["seconds"] is not None else None, ".1%"),
             "count": number(r["count"], ",.0f" if r["count"] is None or r["count"] >= 10 else ".2g")}
            for r in rows]


def text_table(rows: list[dict]) -> str:
    columns = list(rows[0])
    widths = {c: max(len(c), *(len(r[c]) for r in rows)) for c in columns}
    def line(r):
        return "  ".join(r[c].ljust(widths[c]) if c == "part" else r[c].rjust(widths[c]) for c in columns)
    return "\n".join([line({c: c for c in columns}), line({c: "-" * widths[c] for c in columns}),
                      *map(line, rows)])


def report(algo: str, waits: list[list[dict]], updates: list[list[dict]], seeds: list[int]) -> tuple[str, str]:
    """One algorithm's two tables, as text and as markdown."""
    from bench.scaling import markdown  # bench.scaling sets OMP_NUM_THREADS: only once the runs are done
    wait, per_update = median_rows(waits), median_rows(updates)
    whole = wait[0]["seconds"]
    header = (f"{algo}, zenrl train --algo {algo} --stop-when-solved, median of {len(seeds)} seed(s) "
              f"({', '.join(map(str, seeds))})")
    tables = [(f"{header}: where the wait goes", cells(wait, 1.0, "s", whole))]
    if per_update:
        learner, bare = (next(r["seconds"] for r in per_update if r["part"] == part) for part in (PER_UPDATE, BARE))
        times = f": {learner / bare:.1f} x its bare gradient arithmetic" if learner and bare else ""
        tables.append((f"{algo}: the learner's time per update{times}", cells(per_update, 1e3, "ms", learner)))
    text = "\n\n".join(f"{title}\n\n{text_table(rows)}" for title, rows in tables)
    md = "\n".join(f"### {title}\n\n{markdown(rows)}" for title, rows in tables)
    return text, md


# --- one profiled run ---------------------------------------------------------------------------

def read_records(folder: Path) -> dict[str, dict]:
    """The span records in ``folder`` by process name; of two of one name (a restarted actor), the first."""
    records = [json.loads(path.read_text()) for path in folder.glob("*.json")]
    records.sort(key=lambda r: r.get("moments", {}).get("launched", math.inf), reverse=True)
    return {r["name"]: r for r in records}


def profile_run(algo: str, seed: int, folder: Path, bare_steps: int, timeout_s: float) -> dict[str, dict]:
    """Run the command with spans on, then the bare gradient steps; the records of its processes and this."""
    folder.mkdir(parents=True, exist_ok=True)
    for old in folder.glob("*.json"):
        old.unlink()
    with tempfile.TemporaryDirectory(prefix="zenrl-profile-") as tmp:
        run_dir = Path(tmp) / "run"
        command = [sys.executable, "-m", "zenrl", "train", "--algo", algo, "--stop-when-solved", "--seed", str(seed),
                   "--run-dir", str(run_dir)]
        env = {**os.environ, spans.ENV: str(folder.resolve()), spans.LAUNCHED_ENV: repr(time.time())}
        done = subprocess.run(command, cwd=tmp, env=env, capture_output=True, text=True, timeout=timeout_s)
        ended = time.time()
        if done.returncode != 0:
            raise RuntimeError(f"{' '.join(command)} exited {done.returncode}: {done.stderr[-2000:]}")
        config = json.loads((run_dir / "config.json").read_text())
        solved = json.loads((run_dir / "summary.json").read_text())["solved"]
    bench = {"name": BENCH, "moments": {"launched": float(env[spans.LAUNCHED_ENV]), "ended": ended},
             "bare_gradient_step_s": bare_gradient_step_s(config, bare_steps), "solved": solved}
    (folder / f"{BENCH}.json").write_text(json.dumps(bench))
    return read_records(folder)


def random_chunk(cfg, info, seq: int, rng):
    """A chunk of random observations and actions, with no episode ending in it."""
    import numpy as np

    from zenrl.protocol import TrajectoryChunk
    t, n, d = cfg.chunk_steps, cfg.envs_per_actor, info.obs_dim
    return TrajectoryChunk(
        run_id=cfg.run_id, actor_id=0, seq=seq, policy_version=0,
        observations=rng.standard_normal((t + 1, n, d), dtype=np.float32),
        actions=rng.integers(info.num_actions, size=(t, n)), rewards=np.full((t, n), -1.0, np.float32),
        terminated=np.zeros((t, n), bool), truncated=np.zeros((t, n), bool),
        final_observations=np.zeros((0, d), np.float32),
        behaviour_logp=np.full((t, n), -math.log(info.num_actions), np.float32),
        episode_returns=np.zeros(0, np.float32), episode_lengths=np.zeros(0, np.int64),
        episode_steps=np.full(n, seq * t, np.int64))


def bare_gradient_step_s(config: dict, steps: int, warmup: int = 20) -> float:
    """Seconds per gradient step of the updater of the run's ``config``, fed random chunks: the span
    "gradient step" over ``steps`` steps after ``warmup``."""
    import numpy as np
    import torch

    from zenrl.actors.envs import env_info
    from zenrl.algos import get_algorithm
    from zenrl.launch.options import config_from_dict

    cfg = config_from_dict(config)
    torch.set_num_threads(cfg.torch_threads)
    info = env_info(cfg.env_id, cfg.env_kwargs_dict)
    updater = get_algorithm(cfg.algo).make_updater(cfg, info)
    rng, seq = np.random.default_rng(cfg.seed), 0
    with spans.recording(BENCH) as recorder:
        def step_until(count: int) -> None:
            nonlocal seq
            while recorder.count("gradient step") < count:
                updater.observe(random_chunk(cfg, info, seq, rng), 0)
                seq += 1
                while updater.ready():
                    updater.update()
        step_until(warmup)
        seconds, count = recorder.seconds("gradient step"), recorder.count("gradient step")
        step_until(warmup + steps)
        return (recorder.seconds("gradient step") - seconds) / (recorder.count("gradient step") - count)


def csv_rows(algo: str, seed: str, table: str, rows: list[dict]) -> list[dict]:
    return [{"algo": algo, "seed": seed, "table": table, **r} for r in rows]


def main() -> None:
    from bench.startup import load_average
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algos", default="ppo,ac,dqn", help=f"algorithms, comma-separated, of {','.join(ALGOS)}")
    parser.add_argument("--seeds", default="0-2", help=SEEDS_HELP)
    parser.add_argument("--out", default="bench/results/profile", help="folder for profile.md, profile.csv and spans/")
    parser.add_argument("--bare-steps", type=int, default=300, help="bare gradient steps timed after each run")
    parser.add_argument("--timeout", type=float, default=900.0, help="seconds one run may take")
    args = parser.parse_args()
    algos = [a.strip() for a in args.algos.split(",") if a.strip()]
    if not algos or set(algos) - set(ALGOS):
        parser.error(f"--algos {args.algos}: names out of {','.join(ALGOS)}")
    try:
        seeds = parse_seeds(args.seeds)
    except argparse.ArgumentTypeError as exc:
        parser.error(f"--seeds: {exc}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    started_load = load_average()
    print(f"zenrl bench: profile of {', '.join(algos)}, seeds {args.seeds}, load average {started_load}", flush=True)
    texts, mds, csv = [], [], []
    for algo in algos:
        waits, updates = [], []
        for seed in seeds:
            records = profile_run(algo, seed, out / "spans" / f"{algo}-seed{seed}", args.bare_steps, args.timeout)
            waits.append(wait_rows(records))
            updates.append(update_rows(records.get(LEARNER, {}), records[BENCH]["bare_gradient_step_s"]))
            csv += csv_rows(algo, str(seed), "wait", waits[-1]) + csv_rows(algo, str(seed), "per update", updates[-1])
            print(f"  {algo} seed {seed}: the wait {waits[-1][0]['seconds']:.2f} s"
                  f"{'' if records[BENCH]['solved'] else ' (not solved)'}", flush=True)
        text, md = report(algo, waits, updates, seeds)
        texts.append(text)
        mds.append(md)
        csv += csv_rows(algo, "median", "wait", median_rows(waits)) + \
            csv_rows(algo, "median", "per update", median_rows(updates))
    ended_load = load_average()
    note = f"(load average {started_load} at the start, {ended_load} at the end)"
    import pandas as pd
    pd.DataFrame(csv).to_csv(out / "profile.csv", index=False)
    (out / "profile.md").write_text("\n".join(mds) + f"\n{note}\n")
    print("\n" + "\n\n".join(texts) + f"\n\n{note}\n(written to {out / 'profile.md'} and profile.csv)")


if __name__ == "__main__":
    main()
