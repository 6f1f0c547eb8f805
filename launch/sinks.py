"""Live metrics in the process that started the run: one subscription to the run's metrics messages
feeds "sinks" (a callback, a TensorBoard writer, a notebook's progress bar), in either mode.

    feed = MetricsFeed([CallbackSink(fn), tensorboard_sink(cfg)])
    feed.attach(session, run_id)             # in-process: the run's own session sees every message
    feed.connect(endpoint, run_id, ...)      # processes mode: a client of the learner, as zenrl watch is
    while running:
        feed.poll(stop)                      # each record to each sink; a sink's False or error stops the run
    feed.close(summary)                      # the last records, then each sink's close
    feed.raise_for_stop(stop, summary)       # KeyboardInterrupt after a signal's stop; a sink's error again

A sink that returns False, or raises, asks for the stop a Ctrl-C asks for (``StopRequested``): the run
writes its checkpoint and summary, whose ``stopped_by`` names the sink. A sink's error is raised again
once the run has ended. The loops of lockstep.py and supervisor.py poll the feed between their steps,
so a callback runs in the caller's thread, never on one of Zenoh's.
"""
from __future__ import annotations

import importlib.util
import json
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import numpy as np

from zenrl.algos import ConfigError, TrainConfig
from zenrl.protocol import Metrics, ProtocolError, decode_metrics, keys_for
from zenrl.protocol.session import Unreachable, latest_subscriber, open_client

from .errors import TrainingError

CONNECT_WAIT_S = 10.0  # for the processes-mode feed to reach the learner, which listens already
TENSORBOARD_MISSING = "--tensorboard needs the tensorboard package: pip install 'zenrl[tensorboard]'"


class MetricsRecord(NamedTuple):
    """One metrics message, as a sink (and ``zenrl.train``'s callback) receives it."""
    role: str  # "learner" or "actor"
    source_id: str  # "0" for the learner; the actor's id
    env_steps: int  # the learner's env steps: a learner record's own; for an actor's, the newest learner record's
    values: dict[str, float]  # name -> value, as in docs/operations.md#watching-a-run
    timestamp: float  # when the role published it, seconds since the epoch
    host: str  # the publisher's host name
    pid: int  # and its process id


class MetricsReader:
    """The run's valid metrics messages, taken as they arrive from a subscription on ``session``. A
    message is valid only on its own key: one on metrics/actor/7 that claims to be the learner is
    refused. The subscription keeps the newest ``capacity`` messages: metrics are best effort, and a
    reader that falls behind must never hold up the session's delivery (an in-process run's is the
    run's own)."""

    def __init__(self, session, run_id: str, capacity: int = 1024):
        self.run_id, self.keys = run_id, keys_for(run_id)
        self.subscriber = latest_subscriber(session, self.keys.all_metrics, capacity)
        self.refused: set[str] = set()

    def next(self) -> Metrics | None:
        """The next valid message that has arrived, or None when none waits."""
        while (sample := self.subscriber.try_recv()) is not None:
            try:
                message = decode_metrics(sample.payload.to_bytes(), self.run_id)
                if str(sample.key_expr) != self.keys.metrics(message.role, message.source_id):
                    raise ProtocolError("wrong_key", "its role and id are not those of its key")
            except ProtocolError as exc:
                if exc.reason not in self.refused:  # once per reason: a stranger cannot flood the terminal
                    self.refused.add(exc.reason)
                    print(f"zenrl: ignoring a bad metrics message ({exc}); further ones of this kind are ignored "
                          "quietly", file=sys.stderr)
                continue
            return message
        return None

    def undeclare(self) -> None:
        self.subscriber.undeclare()


class Sink:
    """What a feed passes records to. ``record`` returns False to ask for the run to stop (any other
    value goes on); ``close`` is called once, with the summary when the run ended with one."""
    name = "a metrics sink"

    def record(self, record: MetricsRecord) -> bool | None:
        return None

    def close(self, summary: dict | None) -> None:
        pass


class CallbackSink(Sink):
    """``zenrl.train(callback=fn)``: ``fn(record)`` for every record; False stops the run."""
    name = "callback"

    def __init__(self, fn: Callable[[MetricsRecord], object]):
        if not callable(fn):
            raise ConfigError(f"callback must be a function of one record, got {fn!r}")
        self.fn = fn

    def record(self, record: MetricsRecord) -> bool | None:
        return self.fn(record)


class MetricsFeed:
    """A subscription to a run's metrics and the sinks it feeds (see the module's example). Without
    sinks it subscribes to nothing and costs nothing."""

    def __init__(self, sinks=()):
        self.sinks: list[Sink] = [sink for sink in sinks if sink is not None]
        self.stopped_sinks: list[Sink] = []  # those that asked for the stop: closed, but fed no more
        self.reader: MetricsReader | None = None
        self.session = None  # its own client session, in processes mode
        self.learner_steps: int | None = None
        self.stop_reason: str | None = None  # the stop this feed asked for
        self.error: BaseException | None = None
        self.values_fed = 0  # values of the records passed on
        self.closed = False

    def attach(self, session, run_id: str) -> None:
        """Subscribe on ``session``, which the run's roles publish on or reach."""
        if self.sinks and self.reader is None:
            self.reader = MetricsReader(session, run_id)

    def connect(self, endpoint: str, run_id: str, zenoh_config: str, stop) -> None:
        """Subscribe through a client session of its own to ``endpoint`` (the learner's). One that cannot
        reach it stops the run as a sink's error does."""
        if not self.sinks or self.reader is not None:
            return
        try:
            self.session = open_client([endpoint], config_file=zenoh_config or None, wait_s=CONNECT_WAIT_S)
        except Unreachable as exc:
            self._failed("the metrics feed", TrainingError(f"the metrics feed: {exc}"), stop)
            return
        self.attach(self.session, run_id)

    def poll(self, stop=None) -> None:
        """Every record that has arrived, to every sink. A sink's False, or its error, appends its reason to
        ``stop`` (a ``StopRequested``), as a signal would; None: the run is over, nothing to stop."""
        if self.reader is None:
            return
        while (message := self.reader.next()) is not None:
            record = self._record(message)
            self.values_fed += len(record.values)
            for sink in list(self.sinks):
                try:
                    answer = sink.record(record)
                except Exception as exc:  # the run stops cleanly first; raise_for_stop raises it again
                    self.sinks.remove(sink)
                    self._failed(sink.name, exc, stop)
                    continue
                if isinstance(answer, (bool, np.bool_)) and not answer:  # as in SB3: no call after a False
                    self.sinks.remove(sink)
                    self.stopped_sinks.append(sink)
                    self._ask_to_stop(stop, sink.name)

    def _record(self, message: Metrics) -> MetricsRecord:
        own = message.values.get("env_steps")
        if message.role == "learner" and own is not None:
            self.learner_steps = int(own)
        # an actor's record counts in the learner's env steps; before the learner's first, in its own
        steps = own if message.role == "learner" or self.learner_steps is None else self.learner_steps
        return MetricsRecord(message.role, message.source_id, int(steps or 0), dict(message.values),
                             message.timestamp, message.host, message.pid)

    def _failed(self, name: str, exc: BaseException, stop) -> None:
        if self.error is None:
            self.error = exc
        self._ask_to_stop(stop, f"{name} raised {type(exc).__name__}")

    def _ask_to_stop(self, stop, reason: str) -> None:
        if stop is not None and not stop:  # a stop asked for already (a signal's) keeps its reason
            stop.signals.append(reason)
            self.stop_reason = reason

    def close(self, summary: dict | None = None) -> None:
        """With the run's ``summary``: the records still waiting to the sinks, then every sink's close.
        Without (the run failed): only the closes. Once only; the subscription and its session go."""
        if self.closed:
            return
        self.closed = True
        try:
            if summary is not None:
                self.poll(None)
            for sink in [*self.sinks, *self.stopped_sinks]:
                try:
                    sink.close(summary)
                except Exception as exc:
                    self.error = self.error or exc
        finally:
            if self.reader is not None:
                self.reader.undeclare()
            if self.session is not None:
                self.session.close()

    def raise_for_stop(self, stop, summary: dict) -> None:
        """After a run that ended with ``summary``: KeyboardInterrupt when a signal stopped it (not this
        feed's stop request, nor a signal during the final evaluation, after the run had ended); a sink's
        error again, said first."""
        if stop and summary["stopped_by"] and stop.signal != self.stop_reason:
            raise KeyboardInterrupt(stop.signal)
        if self.error is not None:
            print(f"zenrl: {summary['stopped_by'] or 'a metrics sink'}: the run stopped with its checkpoint and "
                  f"summary written in {summary['run_dir']}", file=sys.stderr, flush=True)
            raise self.error


def require_tensorboard(directory: str) -> None:
    """ConfigError, before any run file is touched, when TensorBoard files cannot be written into
    ``directory``: the package is missing (the message names the extra), or the directory cannot be made."""
    if importlib.util.find_spec("tensorboard") is None:
        raise ConfigError(TENSORBOARD_MISSING)
    path = Path(directory)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--tensorboard {directory}: cannot make it ({exc.strerror or exc})") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise ConfigError(f"--tensorboard {directory}: not writable")


class TensorBoardSink(Sink):
    """Every metric as a TensorBoard scalar, against the record's env steps, at the time it was published:
    ``learner/<name>`` and ``actor/<id>/<name>``. The run's config is the text ``config``, and its
    summary, at the end, the text ``summary``. Events go to disk within a second (the writer's own
    thread), so TensorBoard shows a run as it trains. Writes with tensorboard's own event writer: the
    process needs neither torch nor TensorFlow."""
    name = "the TensorBoard writer"
    FLUSH_S = 1.0

    def __init__(self, logdir: Path, config: dict | None = None):
        try:
            from tensorboard.compat.proto.event_pb2 import Event
            from tensorboard.compat.proto.summary_pb2 import Summary
            from tensorboard.summary.writer.event_file_writer import EventFileWriter
        except ImportError as exc:
            raise ConfigError(f"{TENSORBOARD_MISSING} ({exc})") from None
        self.Event, self.Summary = Event, Summary
        self.logdir = Path(logdir)
        self.writer = EventFileWriter(str(self.logdir), max_queue_size=1000, flush_secs=self.FLUSH_S)
        self.scalars = 0
        self.has_config = False
        if config is not None:
            self.add_config(config)

    def add_config(self, config: dict) -> None:
        if not self.has_config:
            self.add_text("config", config)
            self.has_config = True

    def add_text(self, tag: str, values: dict, step: int = 0) -> None:
        """``values`` as JSON, in a Markdown code block, under ``tag`` (TensorBoard's Text tab)."""
        from tensorboard.compat.proto.summary_pb2 import SummaryMetadata
        from tensorboard.compat.proto.tensor_pb2 import TensorProto
        from tensorboard.compat.proto.tensor_shape_pb2 import TensorShapeProto
        from tensorboard.plugins.text.plugin_data_pb2 import TextPluginData
        text = "\n".join("    " + line for line in json.dumps(values, indent=2, sort_keys=True).splitlines())
        metadata = SummaryMetadata(plugin_data=SummaryMetadata.PluginData(
            plugin_name="text", content=TextPluginData(version=0).SerializeToString()))
        tensor = TensorProto(dtype="DT_STRING", string_val=[text.encode()],
                             tensor_shape=TensorShapeProto(dim=[TensorShapeProto.Dim(size=1)]))
        self._add([self.Summary.Value(tag=tag, metadata=metadata, tensor=tensor)], step, time.time())

    def record(self, record: MetricsRecord) -> None:
        prefix = "learner" if record.role == "learner" else f"{record.role}/{record.source_id}"
        self._add([self.Summary.Value(tag=f"{prefix}/{name}", simple_value=float(value))
                   for name, value in sorted(record.values.items())], record.env_steps, record.timestamp)
        self.scalars += len(record.values)

    def _add(self, values: list, step: int, wall_time: float) -> None:
        self.writer.add_event(self.Event(wall_time=wall_time, step=int(step), summary=self.Summary(value=values)))

    def close(self, summary: dict | None) -> None:
        if summary is not None:
            self.add_text("summary", summary, step=int(summary.get("env_steps") or 0))
        self.writer.close()


def tensorboard_sink(cfg: TrainConfig) -> TensorBoardSink | None:
    """The run's TensorBoard writer, into ``--tensorboard DIR``/<the run directory's name> (so several
    runs in one DIR compare side by side), or None without the flag."""
    if not cfg.tensorboard:
        return None
    return TensorBoardSink(Path(cfg.tensorboard) / Path(cfg.run_dir).resolve().name, cfg.to_dict())
