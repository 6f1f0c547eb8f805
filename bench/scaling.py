"""How training scales with actors, what one learner core absorbs, and what weight broadcasts cost.

    python -m bench.scaling [--parts e2e,capacity,broadcast] [--algos dqn,reinforce,ac,ppo] [--actors 1,2,4,8]
                            [--seeds 1] [--capacity-seconds 10] [--capacity-chunks 300]
                            [--subscribers 1,2,4,8] [--broadcasts 50] [--burst-seconds 2]
                            [--out bench/results/scaling]

Three parts, each printed as a table and written as OUT/<part>.csv and OUT/<part>.md:

e2e        For every algorithm and actor count, ``zenrl train --algo A --actors N --seed S
           --stop-when-solved`` with every other setting at its default (processes mode: a learner process
           and N actor processes over loopback TCP), one run at a time. Per setting, medians over seeds of:
           time and env steps to solve, end-to-end env steps/s (the learner's env steps over its wall
           time, start-up included) and the same rate from the learner's first logged row on (start-up
           excluded), the learner's busy fraction (seconds handling chunks, updating and broadcasting
           over its wall seconds), the mean policy lag (of the last 100 chunks), the dropped fraction
           (chunks dropped as stale over chunks received) and the greedy evaluation at the solve. All
           processes share this machine's cores: with more processes than cores, the rows measure
           contention, not scaling, and the table says so. Finished runs are kept under OUT/runs:
           rerun with the same --out to finish a stopped benchmark, or give a fresh --out to measure again.
capacity   The learner alone, on one core (torch limited to one thread): a LearnerLoop with the
           algorithm's defaults on an in-process Zenoh session, fed chunks that a real actor made
           (--capacity-chunks of them, recorded once with the learner's initial weights), each
           relabelled with the learner's current weights version and the next sequence number and
           encoded afresh, as fast as ``handle`` takes them (decode, validate, observe, update,
           broadcast). After --capacity-warmup seconds (DQN's replay fills, torch warms up), the
           rates are counted over --capacity-seconds of time inside ``handle``: chunks/s, env
           steps/s and updates/s (a DQN update pays up to --broadcast-every gradient steps). The
           feeder's re-encoding is outside that time. When the recording runs out it is replayed
           under the next actor id, so every actor's chunks stay in sequence (and it is extended first
           when the warm-up's rate says it would be replayed more than 6 times: REINFORCE keeps each
           pass's unfinished episodes open). Any chunk rejected or dropped during the measurement is
           reported in the table.
broadcast  Each algorithm's default policy weights, encoded as the learner broadcasts them, published
           from a router session (the learner's kind) listening on a free loopback port to N
           subscriber processes (spawned, each a client session as actors are), with BLOCK congestion
           control. Per broadcast, the time from put to the last subscriber's receipt (receipt times on
           the same monotonic clock, sent back in an ack); median and 90th percentile over
           --broadcasts. Then back to back for --burst-seconds: broadcasts/s until every subscriber
           had every message (each counts the messages and bytes it took, and the counts are checked),
           and bytes/s = N x payload bytes x broadcasts/s. Subscribers take the bytes and do not
           decode them.
"""
from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import struct
import sys
import tempfile
import threading
import time
from pathlib import Path

from zenrl.launch.seeds import SEEDS_HELP, parse_seeds

os.environ.setdefault("OMP_NUM_THREADS", "1")

# Heavy imports (torch, pandas, the learner) are inside the functions that use them: the broadcast
# part's subscriber processes are spawned, which imports this file again, and they need only zenoh.

PARTS = ("e2e", "capacity", "broadcast")


def int_list(text: str) -> list[int]:
    try:
        values = [int(part) for part in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give positive integers separated by commas, e.g. 1,2,4,8") \
            from None
    if min(values) < 1 or len(set(values)) < len(values):
        raise argparse.ArgumentTypeError(f"{text!r}: distinct positive integers, e.g. 1,2,4,8")
    return values


def name_list(text: str, choices: tuple[str, ...], what: str) -> list[str]:
    names = [part.strip() for part in text.split(",") if part.strip()]
    unknown = [n for n in names if n not in choices]
    if not names or unknown or len(set(names)) < len(names):
        raise argparse.ArgumentTypeError(f"{text!r}: {what} are distinct names out of {','.join(choices)}")
    return names


def median(values):
    values = [v for v in values if v is not None]
    return statistics.median(values) if values else None


def cores() -> int:
    return os.cpu_count() or 1


# --- tables ----------------------------------------------------------------------------

def formatted(rows: list[dict], formats: dict[str, str]) -> list[dict]:
    """The rows as strings: ``formats`` maps a column to a format spec (',.0f', '.2f'); None is blank."""
    def cell(column, value):
        if value is None or (isinstance(value, float) and value != value):
            return ""
        spec = formats.get(column)
        return format(value, spec) if spec and isinstance(value, (int, float)) else str(value)
    return [{column: cell(column, value) for column, value in row.items()} for row in rows]


def text_table(rows: list[dict]) -> str:
    columns = list(rows[0])
    widths = {c: max(len(c), *(len(r[c]) for r in rows)) for c in columns}
    lines = ["  ".join(c.rjust(widths[c]) for c in columns), "  ".join("-" * widths[c] for c in columns)]
    lines += ["  ".join(r[c].rjust(widths[c]) for c in columns) for r in rows]
    return "\n".join(lines)


def markdown(rows: list[dict]) -> str:
    columns = list(rows[0])
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(r[c] for c in columns) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def report(name: str, header: str, rows: list[dict], formats: dict[str, str], out: Path,
           csv_only: tuple[str, ...] = ()) -> None:
    """Print the table under its header and write OUT/<name>.csv (raw numbers, every column) and
    OUT/<name>.md (the printed columns: all but ``csv_only``)."""
    import pandas as pd
    if not rows:
        print(f"\n{header}\n(no rows)")
        return
    pd.DataFrame(rows).to_csv(out / f"{name}.csv", index=False)
    shown = formatted([{k: v for k, v in row.items() if k not in csv_only} for row in rows], formats)
    (out / f"{name}.md").write_text(f"{header}\n\n{markdown(shown)}")
    print(f"\n{header}\n\n{text_table(shown)}\n(written to {out / name}.csv and .md)", flush=True)


# --- part 1: end to end --------------------------------------------------------------------

def steady_rate(run_dir: Path) -> float | None:
    """Env steps/s between the first and the last row of the run's metrics.csv: the rate once
    chunks flow, without the processes' start-up."""
    import pandas as pd
    try:
        metrics = pd.read_csv(run_dir / "metrics.csv", usecols=["wall_s", "env_steps"])
    except (OSError, ValueError):
        return None
    if len(metrics) < 2 or metrics["wall_s"].iloc[-1] <= metrics["wall_s"].iloc[0]:
        return None
    return float((metrics["env_steps"].iloc[-1] - metrics["env_steps"].iloc[0])
                 / (metrics["wall_s"].iloc[-1] - metrics["wall_s"].iloc[0]))


def dropped_fraction(run: dict) -> float | None:
    received = run.get("chunks_received")
    if received is None:  # a summary from before the learner counted it
        return None
    return run["dropped_chunks"] / received if received else 0.0


def setting(algo: str, actors: int):
    from zenrl.launch.grid_settings import Setting
    return Setting(f"{algo} x{actors}", algo, {"actors": actors})


def e2e_row(algo: str, actors: int, runs: list[dict], out: Path) -> dict:
    solved = [r for r in runs if r["solved"]]
    slug = setting(algo, actors).slug
    return {
        "algo": algo, "actors": actors,
        "processes on cores": f"{actors + 1} on {cores()}" + (" (shared)" if actors + 1 > cores() else ""),
        "seeds solved": f"{len(solved)}/{len(runs)}",
        "median s to solve": median([r["solved_wall_s"] for r in solved]),
        "median env steps to solve": median([r["solved_env_steps"] for r in solved]),
        "median env steps/s": median([r["env_steps_per_s"] for r in runs]),
        "median env steps/s after start-up": median(
            [steady_rate(out / "runs" / f"{slug}-seed{r['seed']}") for r in runs]),
        "median learner busy": median([r.get("learner_busy_fraction") for r in runs]),
        "median policy lag": median([r.get("mean_policy_lag") for r in runs]),
        "median dropped fraction": median([dropped_fraction(r) for r in runs]),
        "median greedy eval": median([r["eval_mean"] for r in runs]),
    }


E2E_FORMATS = {"median s to solve": ",.1f", "median env steps to solve": ",.0f", "median env steps/s": ",.0f",
               "median env steps/s after start-up": ",.0f", "median learner busy": ".2f",
               "median policy lag": ".2f", "median dropped fraction": ".3f", "median greedy eval": ".1f"}


def e2e_header() -> str:
    return (f"End to end (processes mode, --stop-when-solved, every other setting at its default, one run at a "
            f"time): the learner and all actors share this machine's {cores()} cores (os.cpu_count()), so rows "
            f"with more processes than cores measure contention for them, not scaling.")


def run_e2e(algos: list[str], actor_counts: list[int], seeds: list[int], out: Path) -> list[dict]:
    from zenrl.launch.grid import run_grid
    settings = [setting(algo, n) for algo in algos for n in actor_counts]
    print(f"zenrl bench: end to end, {len(settings)} settings x {len(seeds)} seed(s) on {cores()} cores",
          flush=True)
    runs = run_grid(settings, seeds, out, jobs=1, mode="processes", stop_when_solved=True)
    rows = [e2e_row(s.algo, s.overrides["actors"], [r for r in runs if r["setting"] == s.name], out)
            for s in settings]
    import pandas as pd
    pd.DataFrame(runs).drop(columns=["rejected", "actors_seen"], errors="ignore") \
        .sort_values(["setting", "seed"]).to_csv(out / "e2e_runs.csv", index=False)
    return rows


# --- part 2: the learner's capacity ------------------------------------------------------------

class CapacityError(RuntimeError):
    pass


class Recorder:
    """A real actor, on a session of its own, acting with the learner's initial weights (version 0, which
    a LearnerLoop with the same seed publishes as it starts); ``more(count)`` steps it for ``count`` more
    chunks and returns their payloads exactly as it published them."""

    def __init__(self, cfg, algorithm):
        from zenrl.actors.actor import Actor
        from zenrl.learner.checkpoints import seeded_updater
        from zenrl.protocol import Weights, encode_weights, keys_for
        from zenrl.protocol.session import open_session, pull_subscriber, reliable_publisher

        self.algo = cfg.algo
        self.session = open_session()
        try:
            keys = keys_for(cfg.run_id)
            self.sink = pull_subscriber(self.session, keys.all_traj, 1024)
            self.actor = Actor(cfg, algorithm, self.session, 0, 1)
            # The learner's initial weights, encoded as LearnerLoop.broadcast_weights does at version 0
            policy = seeded_updater(cfg, algorithm).policy
            arrays = {k: v.detach().cpu().numpy() for k, v in policy.state_dict().items()}
            weights_pub = reliable_publisher(self.session, keys.weights)
            weights_pub.put(encode_weights(Weights(cfg.run_id, 0, 0, arrays)))
            if not self.actor.wait_for_weights(timeout_s=10.0):
                raise CapacityError(f"{cfg.algo}: the recording actor did not receive the learner's weights "
                                    "within 10 s")
        except BaseException:
            self.close()
            raise

    def more(self, count: int, timeout_s: float = 300.0) -> list[bytes]:
        payloads, deadline = [], time.monotonic() + timeout_s
        while len(payloads) < count:
            self.actor.run_chunk()  # no credit asked: this learner is not the one measured
            wait_until = time.monotonic() + 10.0
            while (sample := self.sink.try_recv()) is None:
                if time.monotonic() > wait_until:
                    raise CapacityError(f"{self.algo}: a recorded chunk did not arrive within 10 s")
                time.sleep(0.0002)
            payloads.append(sample.payload.to_bytes())
            if time.monotonic() > deadline:
                raise CapacityError(f"{self.algo}: recorded only {len(payloads)} of {count} chunks in "
                                    f"{timeout_s:.0f} s; ask for fewer with --capacity-chunks")
        return payloads

    def close(self) -> None:
        self.session.close()


# The recording is replayed under a new actor id when the feed reaches its end. An episode-assembling
# learner (REINFORCE) keeps the last pass's unfinished episodes open, and evicts (drops) them only beyond
# 256 open ones: 8 passes of 32 envs. The recording is extended to keep within this many passes.
MAX_PASSES = 6


def learner_capacity(algo: str, seconds: float, warmup_s: float, chunk_count: int) -> dict:
    import math

    import torch

    from zenrl.algos import get_algorithm
    from zenrl.learner.learner import LearnerLoop
    from zenrl.protocol import decode_chunk, encode_chunk
    from zenrl.protocol.codec import MAX_ACTORS
    from zenrl.protocol.session import open_session

    torch.set_num_threads(1)
    algorithm = get_algorithm(algo)
    cfg = algorithm.config(run_id=f"capacity-{algo}", progress_every=0).validate()
    print(f"zenrl bench: {algo} learner capacity: recording {chunk_count} chunks from a real actor ...", flush=True)
    recorder = Recorder(cfg, algorithm)
    try:
        with tempfile.TemporaryDirectory(prefix="zenrl-capacity-") as run_dir, open_session() as session:
            loop = LearnerLoop(cfg, algorithm, session, Path(run_dir), no_actors_s=None)
            chunks = [decode_chunk(p, loop.admission.limits) for p in recorder.more(chunk_count)]  # they must pass
            position, actor_id, seq = 0, 0, 0

            def feed(budget_s: float) -> tuple[float, int]:
                """Hand chunks to the loop until ``budget_s`` seconds were spent inside handle(); returns
                those seconds and the chunks handed over."""
                nonlocal position, actor_id, seq
                inside, offered, wall_deadline = 0.0, 0, time.monotonic() + 5 * budget_s + 60
                while inside < budget_s:
                    if position == len(chunks):  # replay under a new id, so each actor's stream stays in order
                        position, actor_id, seq = 0, actor_id + 1, 0
                        if actor_id >= MAX_ACTORS:
                            raise CapacityError(f"{algo}: the {len(chunks)} recorded chunks were replayed under "
                                                f"{MAX_ACTORS} actor ids; record more with --capacity-chunks")
                    payload = encode_chunk(chunks[position]._replace(actor_id=actor_id, seq=seq,
                                                                     policy_version=loop.version))
                    position, seq = position + 1, seq + 1
                    started = time.perf_counter()
                    loop.handle(payload, source=actor_id)
                    inside += time.perf_counter() - started
                    offered += 1
                    if time.monotonic() > wall_deadline:
                        raise CapacityError(f"{algo}: feeding took over {5 * budget_s + 60:.0f} s of wall time "
                                            f"for {budget_s:.0f} s inside the learner; is the machine busy?")
                return inside, offered

            warm_s, warm_chunks = feed(warmup_s)
            # The measurement would take about this many chunks (a margin for a rate that grows once warm),
            # from where the warm-up left off, in the passes the warm-up left
            expected = math.ceil(1.5 * warm_chunks / warm_s * seconds)
            needed = math.ceil((position + expected) / max(1, MAX_PASSES - actor_id))
            if needed > len(chunks):
                extra = needed - len(chunks)
                print(f"zenrl bench: {algo}: recording {extra} more chunks, so that {seconds:g} s replay the "
                      f"recording at most {MAX_PASSES} times ...", flush=True)
                # The same actor's next chunks: each id's stream runs on into them in order
                chunks += [decode_chunk(p, loop.admission.limits) for p in recorder.more(extra)]
            before = counters(loop)
            wall_started = time.perf_counter()
            inside, offered = feed(seconds)
            wall = time.perf_counter() - wall_started
            after = counters(loop)
            loop.log.close()
    finally:
        recorder.close()
    delta = {k: after[k] - before[k] for k in before if k != "rejected"}
    problems = [f"{offered - delta['chunks']} rejected ({after['rejected']})"] if offered > delta["chunks"] else []
    if delta["dropped_chunks"]:
        problems.append(f"{delta['dropped_chunks']} dropped")
    return {
        "algo": algo, "chunk env steps": chunks[0].num_steps, "chunk bytes": len(encode_chunk(chunks[0])),
        "chunks/s": delta["chunks"] / inside, "env steps/s": delta["env_steps"] / inside,
        "updates/s": delta["updates"] / inside, "chunks measured": delta["chunks"],
        "recorded chunks": len(chunks), "actor ids": actor_id + 1,
        "s inside handle": inside, "s wall (with feeder)": wall,
        "rejected or dropped": ", ".join(problems) or "none",
    }


def counters(loop) -> dict:
    return {"chunks": sum(loop.stats.chunks_by_actor.values()), "env_steps": loop.env_steps,
            "updates": loop.updates, "dropped_chunks": loop.stats.dropped_chunks,
            "rejected": loop.admission.rejections()}


CAPACITY_FORMATS = {"chunk bytes": ",d", "chunks/s": ",.0f", "env steps/s": ",.0f", "updates/s": ",.1f",
                    "chunks measured": ",d", "recorded chunks": ",d", "s inside handle": ".1f",
                    "s wall (with feeder)": ".1f"}


def capacity_header(seconds: float) -> str:
    return (f"Learner capacity, measured apart from the actors: one learner core (torch 1 thread) fed pre-made "
            f"chunks as fast as it takes them (decode, validate, observe, update, broadcast), rates over "
            f"{seconds:g} s inside LearnerLoop.handle, every setting at the algorithm's default.")


# --- part 3: broadcasting weights ---------------------------------------------------------------

BROADCAST_RUN = "bench-broadcast"
# An ack: subscriber index, seq, messages and bytes received so far, the monotonic time of receipt
ACK = struct.Struct("<iqqqd")
TAG = struct.Struct("<qB")  # the put's attachment: seq, what to do with it
REPLY, SILENT, STOP = 0, 1, 2


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def subscriber_main(endpoint: str, index: int, parent_pid: int) -> None:
    """A subscriber process: a client session, as actors have, that takes every weights message and
    acks those asked for with its receipt time."""
    import zenoh

    from zenrl.protocol import keys_for
    from zenrl.protocol.session import open_client, reliable_publisher

    def watch_parent() -> None:
        while os.getppid() == parent_pid:
            time.sleep(0.5)
        os._exit(1)  # the benchmark is gone; no subscriber outlives it
    threading.Thread(target=watch_parent, daemon=True).start()
    keys = keys_for(BROADCAST_RUN)
    with open_client([endpoint], wait_s=60.0) as session:
        subscriber = session.declare_subscriber(keys.weights, zenoh.handlers.FifoChannel(256))
        ack = reliable_publisher(session, f"{keys.prefix}/ack/{index}")
        received = received_bytes = 0
        while True:
            sample = subscriber.recv()
            at = time.monotonic()
            payload = sample.payload.to_bytes()  # the bytes in hand, as an actor takes them before decoding
            seq, what = TAG.unpack(sample.attachment.to_bytes())
            if what == STOP:
                return
            received, received_bytes = received + 1, received_bytes + len(payload)
            if what == REPLY:
                ack.put(ACK.pack(index, seq, received, received_bytes, at))


class Acks:
    """The subscribers' acks, collected on the publisher's session: (index, seq) -> (messages received,
    bytes received, receipt time)."""

    def __init__(self, session):
        import zenoh
        self.sub = session.declare_subscriber(f"zenrl/{BROADCAST_RUN}/ack/*", zenoh.handlers.FifoChannel(65536))
        self.got: dict[tuple[int, int], tuple[int, int, float]] = {}

    def wait(self, seq: int, subscribers: int, timeout_s: float, what: str) -> bool:
        """Whether all ``subscribers`` acked ``seq`` within ``timeout_s``; ``what`` names the wait in the
        error when it is a must (timeout_s < 0 means: do not raise, just say)."""
        must = timeout_s >= 0
        deadline = time.monotonic() + abs(timeout_s)
        while True:
            while (sample := self.sub.try_recv()) is not None:
                index, got_seq, *counts = ACK.unpack(sample.payload.to_bytes())
                self.got[(index, got_seq)] = tuple(counts)
            if all((i, seq) in self.got for i in range(subscribers)):
                return True
            if time.monotonic() > deadline:
                if must:
                    missing = [i for i in range(subscribers) if (i, seq) not in self.got]
                    raise TimeoutError(f"{what}: subscriber(s) {missing} did not ack broadcast {seq} within "
                                       f"{abs(timeout_s):.0f} s")
                return False
            time.sleep(0.0001)

    def times(self, seq: int, subscribers: int) -> list[float]:
        return [self.got[(i, seq)][2] for i in range(subscribers)]

    def received(self, seq: int, index: int) -> tuple[int, int]:
        """Messages and bytes subscriber ``index`` had received when it took broadcast ``seq``."""
        return self.got[(index, seq)][:2]


def weights_payload(algo: str) -> tuple[bytes, float]:
    """The algorithm's default policy weights as LearnerLoop.broadcast_weights encodes them, and the
    median milliseconds that encoding takes (state_dict to numpy to msgpack)."""
    from zenrl.actors.envs import env_info
    from zenrl.algos import get_algorithm
    from zenrl.protocol import Weights, encode_weights

    algorithm = get_algorithm(algo)
    cfg = algorithm.config(run_id=BROADCAST_RUN)
    info = env_info(cfg.env_id)
    learner = algorithm.make_updater(cfg, info)
    times = []
    for version in range(20):
        started = time.perf_counter()
        arrays = {k: v.detach().cpu().numpy() for k, v in learner.policy.state_dict().items()}
        payload = encode_weights(Weights(BROADCAST_RUN, version, 0, arrays))
        times.append(time.perf_counter() - started)
    return payload, 1000 * statistics.median(times)


def measure_broadcasts(pub, acks: Acks, payload: bytes, encode_ms: float, subscribers: int, seq: int, count: int,
                       burst_s: float, algo: str) -> tuple[dict, int]:
    """Timed broadcasts of ``payload``, then a back-to-back burst; returns the row and the next seq."""
    latencies, puts = [], []
    for _ in range(count):
        started = time.monotonic()
        pub.put(payload, attachment=TAG.pack(seq, REPLY))
        puts.append(time.monotonic() - started)
        acks.wait(seq, subscribers, 30.0, f"{algo} broadcast to {subscribers}")
        latencies.append(max(acks.times(seq, subscribers)) - started)
        seq += 1
    before = [acks.received(seq - 1, i) for i in range(subscribers)]
    sent, started = 0, time.monotonic()
    while time.monotonic() - started < burst_s:  # back to back: BLOCK holds the publisher when they fall behind
        pub.put(payload, attachment=TAG.pack(seq, SILENT))
        seq, sent = seq + 1, sent + 1
    pub.put(payload, attachment=TAG.pack(seq, REPLY))
    sent += 1
    acks.wait(seq, subscribers, 60.0 + 10 * burst_s, f"{algo} burst to {subscribers}")
    elapsed = max(acks.times(seq, subscribers)) - started
    after = [acks.received(seq, i) for i in range(subscribers)]
    short = [i for i in range(subscribers)
             if (after[i][0] - before[i][0], after[i][1] - before[i][1]) != (sent, sent * len(payload))]
    if short:
        raise RuntimeError(f"{algo}: subscriber(s) {short} missed messages or bytes of a reliable BLOCK burst")
    rate = sent / elapsed
    latencies_ms = sorted(1000 * x for x in latencies)
    row = {"algo": algo, "subscribers": subscribers, "payload bytes": len(payload), "median ms encode": encode_ms,
           "median ms put (publisher)": 1000 * statistics.median(puts),
           "median ms to all received": statistics.median(latencies_ms),
           "p90 ms to all received": latencies_ms[min(len(latencies_ms) - 1, int(0.9 * len(latencies_ms)))],
           "back-to-back broadcasts/s": rate, "bytes/s": subscribers * len(payload) * rate,
           "MB/s (bytes/s / 1e6)": subscribers * len(payload) * rate / 1e6}
    return row, seq + 1


def run_broadcast(algos: list[str], counts: list[int], broadcasts: int, burst_s: float) -> list[dict]:
    import multiprocessing as mp

    from zenrl.protocol import keys_for
    from zenrl.protocol.session import open_hub, reliable_publisher

    payloads = {algo: weights_payload(algo) for algo in algos}
    rows = []
    context = mp.get_context("spawn")
    for n in counts:
        endpoint = free_endpoint()
        print(f"zenrl bench: broadcast to {n} subscriber process(es) over {endpoint} ...", flush=True)
        with open_hub([endpoint]) as session:
            pub = reliable_publisher(session, keys_for(BROADCAST_RUN).weights)
            acks = Acks(session)
            processes = [context.Process(target=subscriber_main, args=(endpoint, i, os.getpid()), daemon=True)
                         for i in range(n)]
            for process in processes:
                process.start()
            try:
                seq = join_subscribers(pub, acks, payloads[algos[0]][0], n, processes)
                for algo in algos:
                    payload, encode_ms = payloads[algo]
                    row, seq = measure_broadcasts(pub, acks, payload, encode_ms, n, seq, broadcasts, burst_s, algo)
                    rows.append(row)
            finally:
                pub.put(b"", attachment=TAG.pack(-1, STOP))
                for process in processes:
                    process.join(timeout=10)
                    if process.is_alive():
                        print(f"zenrl bench: subscriber pid {process.pid} did not stop within 10 s; "
                              f"terminating it", file=sys.stderr, flush=True)
                        process.terminate()
                        process.join(timeout=5)
    return rows


def join_subscribers(pub, acks: Acks, payload: bytes, n: int, processes, timeout_s: float = 120.0) -> int:
    """Probe until every subscriber has one: their sessions connect and subscribe in their own time.
    Returns the next seq."""
    seq, deadline = 0, time.monotonic() + timeout_s
    while True:
        pub.put(payload, attachment=TAG.pack(seq, REPLY))
        if acks.wait(seq, n, -0.25, "join"):
            return seq + 1
        dead = [p.pid for p in processes if not p.is_alive()]
        if dead:
            raise RuntimeError(f"subscriber process(es) {dead} exited before receiving a broadcast")
        if time.monotonic() > deadline:
            raise TimeoutError(f"not all of {n} subscribers received a probe within {timeout_s:.0f} s")
        seq += 1


BROADCAST_FORMATS = {"payload bytes": ",d", "median ms put (publisher)": ".3f", "median ms to all received": ".2f",
                     "p90 ms to all received": ".2f", "back-to-back broadcasts/s": ",.0f", "bytes/s": ",.0f",
                     "MB/s (bytes/s / 1e6)": ",.1f", "median ms encode": ".3f"}


def broadcast_header(broadcasts: int, burst_s: float) -> str:
    return (f"Weights broadcast from a router session to N subscriber processes (client sessions, loopback TCP, "
            f"BLOCK congestion control): put to the last receipt, over {broadcasts} broadcasts; back to back "
            f"for {burst_s:g} s, bytes/s = N x payload x broadcasts/s. The publisher and all N subscribers "
            f"share this machine's {cores()} cores (os.cpu_count()).")


# --- main ----------------------------------------------------------------------------------

def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--parts", default=",".join(PARTS), type=lambda t: name_list(t, PARTS, "--parts"),
                        help="which parts to run (default all: e2e,capacity,broadcast)")
    parser.add_argument("--algos", default="dqn,reinforce,ac,ppo",
                        type=lambda t: name_list(t, ("dqn", "reinforce", "ac", "ppo"), "--algos"))
    parser.add_argument("--actors", default="1,2,4,8", type=int_list, help="actor counts of the e2e part")
    parser.add_argument("--seeds", default="1", type=parse_seeds, help=f"seeds of the e2e part: {SEEDS_HELP}")
    parser.add_argument("--capacity-seconds", type=float, default=10.0,
                        help="seconds inside the learner per algorithm, after the warm-up")
    parser.add_argument("--capacity-warmup", type=float, default=2.0, help="seconds inside the learner first, "
                        "not counted")
    parser.add_argument("--capacity-chunks", type=int, default=300, help="chunks recorded from a real actor")
    parser.add_argument("--subscribers", default="1,2,4,8", type=int_list, help="subscriber counts of the "
                        "broadcast part")
    parser.add_argument("--broadcasts", type=int, default=50, help="timed broadcasts per algorithm and count")
    parser.add_argument("--burst-seconds", type=float, default=2.0, help="back-to-back publishing per algorithm "
                        "and count")
    parser.add_argument("--out", default="bench/results/scaling")
    args = parser.parse_args()
    for flag in ("capacity_seconds", "capacity_warmup", "burst_seconds"):
        if not getattr(args, flag) > 0:
            parser.error(f"--{flag.replace('_', '-')} must be > 0")
    if args.capacity_chunks < 1 or args.broadcasts < 1:
        parser.error("--capacity-chunks and --broadcasts must be >= 1")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "machine.json").write_text(json.dumps({"cpu_count": cores(), "python": sys.version.split()[0],
                                                  "when": time.strftime("%Y-%m-%d %H:%M:%S")}, indent=2) + "\n")
    started = time.monotonic()
    if "e2e" in args.parts:
        rows = run_e2e(args.algos, args.actors, args.seeds, out)
        report("e2e", e2e_header(), rows, E2E_FORMATS, out)
    if "capacity" in args.parts:
        rows = [learner_capacity(algo, args.capacity_seconds, args.capacity_warmup, args.capacity_chunks)
                for algo in args.algos]
        report("capacity", capacity_header(args.capacity_seconds), rows, CAPACITY_FORMATS, out)
    if "broadcast" in args.parts:
        rows = run_broadcast(args.algos, args.subscribers, args.broadcasts, args.burst_seconds)
        report("broadcast", broadcast_header(args.broadcasts, args.burst_seconds), rows, BROADCAST_FORMATS, out,
               csv_only=("bytes/s",))
    print(f"\nzenrl bench: done in {time.monotonic() - started:.0f} s", flush=True)


if __name__ == "__main__":
    main()
