"""Live metrics subscribers: ``zenrl watch`` (a live view, or JSON lines) and ``zenrl record`` (CSV).

Both are plain Zenoh subscribers to ``zenrl/<run_id>/metrics/**``; they need nothing from the run
but its id and an endpoint to connect to, so they work from any machine that can reach it
(``watch_target`` finds both in a run directory).

    with open_client([endpoint]) as session:
        for message in metrics_messages(session, run_id, duration_s):
            ...
"""
from __future__ import annotations

import csv
import json
import sys
import time
from collections.abc import Iterator
from pathlib import Path

from zenrl.algos import ALGORITHMS
from zenrl.learner.run_files import read_json
from zenrl.protocol import Metrics, ProtocolError, check_run_id, decode_metrics, keys_for
from zenrl.protocol.session import DEFAULT_LISTEN, open_client, pull_subscriber

from .errors import TrainingError
from .rundir import check_endpoint

RECORD_COLUMNS = ("timestamp", "run_id", "role", "source_id", "host", "pid", "name", "value")
LIVE_FIELDS = {  # what the live view shows of each role, in order: (metric, label, format)
    "learner": (("env_steps", "steps", "{:,.0f}"), ("steps_per_s", "steps/s", "{:,.0f}"),
                ("episodes", "episodes", "{:,.0f}"), ("recent_return", "return(100)", "{:.1f}"),
                ("weights_version", "weights v", "{:.0f}"), ("policy_lag", "lag", "{:.2f}"),
                ("actors_alive", "actors", "{:.0f}"), ("actors_silent", "silent", "{:.0f}"),
                *((name, label, "{:.3f}") for name, label in dict.fromkeys(
                    pair for algorithm in ALGORITHMS.values() for pair in algorithm.headline_metrics)),
                ("loss_*", "", "{:.4g}"), ("rejected", "rejected", "{:.0f}")),
    "actor": (("steps_per_s", "steps/s", "{:,.0f}"), ("episodes", "episodes", "{:,.0f}"),
              ("recent_return", "return(100)", "{:.1f}"), ("policy_version", "weights v", "{:.0f}"),
              ("rejected_weights", "rejected weights", "{:.0f}"), ("ignored_weights", "ignored weights", "{:.0f}"),
              ("ignored_progress", "ignored progress", "{:.0f}"), ("ignored_stops", "ignored stops", "{:.0f}"),
              ("renumbered", "renumbered", "{:.0f}")),
}
# Counts of things gone wrong: shown once there is one, so a quiet run's line says only what it does
SHOWN_WHEN_NONZERO = frozenset({"actors_silent", "rejected", "rejected_weights", "ignored_weights", "ignored_progress",
                                "ignored_stops", "renumbered"})


def watch_target(run: str, connect: str) -> tuple[str, str]:
    """(run id, endpoint) of ``run``: a run id, or a run directory whose config.json names the id and
    whose endpoint.txt names the learner's endpoint (which may not be the default port)."""
    path = Path(run)
    if path.is_dir():
        if (path / "summary.json").exists():
            raise TrainingError(f"{path}: the run has finished (summary.json); its record is metrics.csv, and "
                                f"zenrl plot {path} draws it")
        config = read_json(path / "config.json")
        endpoint = path / "endpoint.txt"
        written = endpoint.read_text().strip() if endpoint.exists() else ""
        if not written and not connect:
            raise TrainingError(f"{path}: no endpoint.txt (an in-process run has no endpoint to watch); "
                                "give --connect")
        check_endpoint(f"{endpoint}:", written)
        return check_run_id(str(config.get("run_id", ""))), connect or written
    return check_run_id(run), connect or DEFAULT_LISTEN


def metrics_messages(session, run_id: str, duration_s: float | None) -> Iterator[Metrics]:
    """Every valid metrics message of the run, until ``duration_s`` passes (None: forever). A message
    is valid only on its own key: one on metrics/actor/7 that claims to be the learner is refused."""
    keys = keys_for(run_id)
    subscriber = pull_subscriber(session, keys.all_metrics, 1024)
    deadline = None if duration_s is None else time.monotonic() + duration_s
    refused: set[str] = set()
    while deadline is None or time.monotonic() < deadline:
        sample = subscriber.try_recv()
        if sample is None:
            time.sleep(0.02)
            continue
        try:
            message = decode_metrics(sample.payload.to_bytes(), run_id)
            if str(sample.key_expr) != keys.metrics(message.role, message.source_id):
                raise ProtocolError("wrong_key", "its role and id are not those of its key")
        except ProtocolError as exc:
            if exc.reason not in refused:  # once per reason: a stranger cannot flood the terminal
                refused.add(exc.reason)
                print(f"zenrl: ignoring a bad metrics message ({exc}); further ones of this kind are ignored "
                      "quietly", file=sys.stderr)
            continue
        yield message


def spreadsheet_safe(text: str) -> str:
    """A CSV cell a spreadsheet shows as text: one that begins with = + - @ (or a tab or carriage return)
    would be taken for a formula, so it gets a leading apostrophe."""
    return f"'{text}" if text[:1] in ("=", "+", "-", "@", "\t", "\r") else text


def as_json(message: Metrics) -> str:
    return json.dumps({"run_id": message.run_id, "role": message.role, "source_id": message.source_id,
                       "host": message.host, "pid": message.pid, "timestamp": message.timestamp,
                       "values": message.values}, sort_keys=True)


def printable(text: str, max_chars: int = 64) -> str:
    """``text`` fit for a terminal: unprintable characters (escape sequences, control codes,
    bidirectional overrides) become '?', and it is cut to ``max_chars``. decode_metrics refuses such
    labels already; this is the second line of defence, where the text meets the terminal."""
    return "".join(c if c.isprintable() else "?" for c in str(text)[:max_chars])


def live_line(message: Metrics) -> str:
    values = message.values
    parts = [f"{printable(message.role)} {printable(message.source_id)}@{printable(message.host)}:{message.pid}"]
    for name, label, fmt in LIVE_FIELDS.get(message.role, ()):
        names = sorted(k for k in values if k.startswith(name[:-1])) if name.endswith("*") else [name]
        for key in names:
            if key in values and (values[key] != 0 or key not in SHOWN_WHEN_NONZERO):
                parts.append(f"{label or printable(key)} {fmt.format(values[key])}")
    return " | ".join(parts)


CONNECT_WAIT_S = 30.0  # how long watch and record try to reach the run when no --duration bounds them


def connect_wait(duration_s: float | None) -> float:
    return CONNECT_WAIT_S if duration_s is None else duration_s


def watch(connect: str, run_id: str, as_json_lines: bool, duration_s: float | None,
          zenoh_config: str | None = None) -> int:
    """Prints each role's newest metrics; returns how many messages arrived."""
    count = 0
    latest: dict[tuple[str, str], str] = {}
    with open_client([connect], config_file=zenoh_config, wait_s=connect_wait(duration_s)) as session:
        if not as_json_lines:
            print(f"zenrl watch: run {run_id} via {connect} (Ctrl-C to stop)", file=sys.stderr, flush=True)
        for message in metrics_messages(session, run_id, duration_s):
            count += 1
            if as_json_lines:
                print(as_json(message), flush=True)
                continue
            latest[(message.role, message.source_id)] = live_line(message)
            if sys.stdout.isatty():  # redraw the block of one line per role in place
                print("\033[H\033[J" + "\n".join(latest[k] for k in sorted(latest)), flush=True)
            else:
                print(latest[(message.role, message.source_id)], flush=True)
    return count


def record(connect: str, run_id: str, out: Path, duration_s: float | None, zenoh_config: str | None = None) -> int:
    """Appends every metrics message to ``out`` in long format, one row per value; returns rows written."""
    out = Path(out)
    new_file = not out.exists() or out.stat().st_size == 0
    rows = 0
    # The session first: a run that cannot be reached leaves no empty file behind
    with open_client([connect], config_file=zenoh_config, wait_s=connect_wait(duration_s)) as session, \
            open(out, "a", newline="") as f:
        writer = csv.writer(f)
        if new_file:
            writer.writerow(RECORD_COLUMNS)
        print(f"zenrl record: run {run_id} via {connect} -> {out} (Ctrl-C to stop)", file=sys.stderr, flush=True)
        for message in metrics_messages(session, run_id, duration_s):
            for name, value in sorted(message.values.items()):
                writer.writerow((message.timestamp, message.run_id, *map(spreadsheet_safe, (
                    message.role, message.source_id, message.host)), message.pid, spreadsheet_safe(name), value))
                rows += 1
            f.flush()
    return rows
