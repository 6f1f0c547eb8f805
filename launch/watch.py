"""Live metrics subscribers: ``zenrl watch`` (a live view, or JSON lines) and ``zenrl record`` (CSV, or
TensorBoard's event files through the writer of ``zenrl train --tensorboard``).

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
import shutil
import sys
import time
from collections.abc import Iterator
from pathlib import Path

from zenrl.algos import ALGORITHMS
from zenrl.algos.config import actor_limits
from zenrl.learner.run_files import RunFileError, check_regular_file, read_json
from zenrl.protocol import Metrics, ProtocolError, check_run_id, decode_run_config, keys_for
from zenrl.protocol.metrics_limits import metrics_limits
from zenrl.protocol.session import DEFAULT_LISTEN, latest_subscriber, open_client

from .errors import TrainingError
from .rundir import check_endpoint
from .sinks import MetricsFeed, MetricsReader, MetricsRecord, Sink
from .tensorboard import TensorBoardSink, require_tensorboard
from .watch_view import LiveView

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
        written = read_endpoint(endpoint) if endpoint.exists() else ""
        if not written and not connect:
            raise TrainingError(f"{path}: no endpoint.txt (an in-process run has no endpoint to watch); "
                                "give --connect")
        check_endpoint(f"{endpoint}:", written)
        return check_run_id(str(config.get("run_id", ""))), connect or written
    return check_run_id(run), connect or DEFAULT_LISTEN


MOST_ENDPOINT_BYTES = 1024  # an endpoint.txt holds one endpoint, as the learner writes it


def read_endpoint(path: Path) -> str:
    """The endpoint an endpoint.txt names (``check_endpoint`` then checks it); RunFileError naming the
    file for one that is no line of text a learner writes."""
    check_regular_file(path)
    try:
        with open(path, "rb") as f:
            data = f.read(MOST_ENDPOINT_BYTES + 1)
        text = data.decode()
    except OSError as exc:
        raise RunFileError(f"{path}: cannot be read ({exc.strerror or type(exc).__name__})") from None
    except UnicodeDecodeError:
        raise RunFileError(f"{path}: not a text file") from None
    if len(data) > MOST_ENDPOINT_BYTES or len(text.split()) > 1 or not text.strip().isprintable():
        raise RunFileError(f"{path}: not one endpoint as a learner writes it")
    return text.strip()


def tensorboard_target(run: str, run_id: str, directory: str) -> tuple[Path, dict | None]:
    """Where ``zenrl record RUN --tensorboard DIR`` writes, and the config it writes as text: a run
    directory's name and its config.json, as ``zenrl train --tensorboard`` would; a bare run id's own
    name, and the config its learner publishes (None here)."""
    path = Path(run)
    if path.is_dir():
        return Path(directory) / path.resolve().name, read_json(path / "config.json")
    return Path(directory) / run_id, None


def metrics_messages(session, run_id: str, duration_s: float | None) -> Iterator[Metrics]:
    """Every valid metrics message of the run (``MetricsReader``), until ``duration_s`` passes (None:
    forever)."""
    reader = MetricsReader(session, run_id)
    deadline = None if duration_s is None else time.monotonic() + duration_s
    while deadline is None or time.monotonic() < deadline:
        message = reader.next()
        if message is None:
            time.sleep(0.02)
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
    """Prints the newest metrics of the run's learner and actors (``LiveView``: a screenful at most, and
    what came from no source of the run counted, not shown); returns how many messages were shown."""
    count = 0
    on_terminal = sys.stdout.isatty()
    size = shutil.get_terminal_size()
    view = LiveView(rows=size.lines, render=live_line, columns=size.columns if on_terminal else None)
    with open_client([connect], config_file=zenoh_config, wait_s=connect_wait(duration_s)) as session:
        if not as_json_lines:
            print(f"zenrl watch: run {run_id} via {connect} (Ctrl-C to stop)", file=sys.stderr, flush=True)
        try:
            for message in metrics_messages(session, run_id, duration_s):
                if message.row:  # a metrics.csv row: watch shows the live metrics, and metrics.csv has the rows
                    continue
                if not view.admit(message):
                    if not on_terminal and (news := view.refused_news(time.monotonic())):
                        print(f"zenrl watch: {news}", file=sys.stderr, flush=True)
                    continue
                count += 1
                if as_json_lines:
                    print(as_json(message), flush=True)
                elif on_terminal:  # redraw the block of one line per source in place
                    if lines := view.block(time.monotonic()):
                        print("\033[H\033[J" + "\n".join(lines), flush=True)
                else:
                    for line in view.line(message, time.monotonic()):
                        print(line, flush=True)
        finally:
            if view.refused:
                print(f"zenrl watch: {view.refused_line()}", file=sys.stderr, flush=True)
    return count


class CsvRecord(Sink):
    """``zenrl record --out``: every value as a row of a long-format CSV file, appended to, flushed with
    each message."""
    name = "the CSV record"

    def __init__(self, out: Path, run_id: str):
        new_file = not out.exists() or out.stat().st_size == 0
        self.run_id, self.file = run_id, open(out, "a", newline="")
        self.writer = csv.writer(self.file)
        if new_file:
            self.writer.writerow(RECORD_COLUMNS)

    def record(self, record: MetricsRecord) -> None:
        if record.kind != "live":  # the rows are metrics.csv's, in the run directory
            return
        for name, value in sorted(record.values.items()):
            self.writer.writerow((record.timestamp, self.run_id, *map(spreadsheet_safe, (
                record.role, record.source_id, record.host)), record.pid, spreadsheet_safe(name), value))
        self.file.flush()

    def close(self, summary: dict | None) -> None:
        self.file.close()


def record(connect: str, run_id: str, out: Path | None, duration_s: float | None, zenoh_config: str | None = None,
           tensorboard: Path | None = None, config: dict | None = None) -> int:
    """Appends every metrics message to ``out`` in long format, one row per value, and with
    ``tensorboard`` (the run's directory of event files) writes every value as a TensorBoard scalar there,
    as ``zenrl train --tensorboard`` does (``TensorBoardSink``), with ``config`` as its text (without one,
    the config the learner publishes). Returns the values recorded."""
    if tensorboard is not None:  # before the session, and before any file
        require_tensorboard(str(tensorboard.parent))
    # The session first: a run that cannot be reached leaves no empty file behind
    with open_client([connect], config_file=zenoh_config, wait_s=connect_wait(duration_s)) as session:
        writer = TensorBoardSink(tensorboard, config) if tensorboard is not None else None
        feed = MetricsFeed([CsvRecord(Path(out), run_id) if out is not None else None, writer],
                           limits=metrics_limits(config))
        feed.attach(session, run_id)
        configs = latest_subscriber(session, keys_for(run_id).config) if writer and config is None else None
        where = " and ".join(str(path) for path in (out, tensorboard) if path is not None)
        print(f"zenrl record: run {run_id} via {connect} -> {where} (Ctrl-C to stop)", file=sys.stderr, flush=True)
        deadline = None if duration_s is None else time.monotonic() + duration_s
        try:
            while deadline is None or time.monotonic() < deadline:
                feed.poll()
                if feed.error is not None:
                    raise feed.error
                if configs is not None and (sample := configs.try_recv()) is not None:
                    try:  # the learner re-publishes its config every second
                        writer.add_config(decode_run_config(sample.payload.to_bytes(), run_id, actor_limits()).config)
                        configs = None
                    except ProtocolError:
                        pass
                time.sleep(0.02)
        finally:
            feed.close()
    return feed.values_fed
