"""Live metrics in the process that started the run: one subscription to the run's metrics messages
feeds "sinks" (a callback, a TensorBoard writer, a notebook's progress bar), in either mode.

    feed = MetricsFeed([CallbackSink(fn), tensorboard_sink(cfg)])
    feed.attach(session, run_id)             # in-process: the run's own session sees every message
    feed.connect(endpoint, run_id, ...)      # processes mode: a client of the learner, as zenrl watch is
    while running:
        feed.poll(stop)                      # each record to each sink; a sink's False or error stops the run
    feed.close(summary)                      # the last records, then each sink's close
    feed.raise_for_stop(stop, summary)       # KeyboardInterrupt after a signal's stop; a sink's error again

Records are the learner's metrics.csv rows, each as it is written (``kind`` "episode", "update" or
"eval"), and every role's live metrics, about once a second (``kind`` "live"). A message enters only if
it holds what the run can produce (protocol/metrics_limits.py) and comes from a source of the run, with
no more names than a source has (metrics_gate.py; learner-role ones only from the run's learner once
``expect_learner`` is told it); the rest is refused and counted. A poll takes a bounded share of what
waits, so a flood cannot keep the caller's loop from its stop.

A user's callback that returns False, or raises, asks for the stop a Ctrl-C asks for
(``StopRequested``): the run writes its checkpoint and summary, whose ``stopped_by`` names it, and its
error is raised again once the run has ended. The other sinks (the TensorBoard writer, a notebook's bar,
a CSV record) never end a run: an error of theirs is said once and counted, and the run goes on, so no
message from the network can end it through them. The loops of lockstep.py and supervisor.py poll the
feed between their steps, so a callback runs in the caller's thread, never on one of Zenoh's.
"""
from __future__ import annotations

import os
import socket
import sys
from collections import Counter
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from zenrl.algos import ConfigError
from zenrl.protocol import Metrics, ProtocolError, decode_metrics, keys_for
from zenrl.protocol.metrics_limits import MetricsLimits, check_metrics
from zenrl.protocol.session import BoundedInbox, Unreachable, open_client

from .errors import TrainingError
from .metrics_gate import MetricsGate, metrics_source

CONNECT_WAIT_S = 10.0  # for the processes-mode feed to reach the learner, which listens already
# Messages a subscription holds for a reader that has not taken them: the rows of a few seconds at full speed
READER_CAPACITY = 8192
MAX_METRICS_BYTES = 64 * 1024  # a message of the most values decode_metrics takes, with the longest names
# Messages one poll takes at most: a flood cannot keep the caller's loop (and its stop) waiting
POLL_MAX_MESSAGES = 256


class MetricsRecord(NamedTuple):
    """One metrics message, as a sink (and ``zenrl.train``'s callback) receives it."""
    role: str  # "learner" or "actor"
    source_id: str  # "0" for the learner; the actor's id
    env_steps: int  # the learner's env steps: a learner record's own; for an actor's, the newest learner record's
    values: dict[str, float]  # name -> value: a metrics.csv row's columns, or docs/operations.md#watching-a-run's
    timestamp: float  # when the role published it, seconds since the epoch
    host: str  # the publisher's host name
    pid: int  # and its process id
    kind: str = "live"  # "episode", "update" or "eval": a metrics.csv row of that kind; "live": live metrics


class MetricsReader:
    """The run's valid metrics messages, taken as they arrive from a subscription on ``session``. A
    message is valid only on its own key (one on metrics/actor/7 that claims to be the learner is
    refused), with values the run can produce (``limits``, from its config), and, with a ``gate``
    (metrics_gate.py), from a source of the run. Refusals are counted by reason in ``refused``. The
    subscription (``BoundedInbox``) holds at most ``capacity`` messages, taken from each source in turn:
    metrics are best effort, and a reader that falls behind must never hold up the session's delivery
    (an in-process run's is the run's own), so the oldest of the longest queue go, counted in
    ``dropped`` and said once."""

    def __init__(self, session, run_id: str, capacity: int = READER_CAPACITY, limits: MetricsLimits | None = None,
                 gate: MetricsGate | None = None):
        self.run_id, self.keys = run_id, keys_for(run_id)
        self.limits = limits or MetricsLimits()
        self.gate = gate
        self.inbox = BoundedInbox(session, self.keys.all_metrics, capacity, MAX_METRICS_BYTES,
                                  source=metrics_source if gate is not None else str)
        self._refused: Counter[str] = Counter()
        self.taken = 0  # messages taken from the inbox, valid or not
        self.told_dropped = False

    @property
    def refused(self) -> Counter[str]:
        """Refusals by reason, with those the inbox refused unread (on no source's key, too large)."""
        return self._refused + Counter({"not_a_source": self.inbox.bad_key, "too_large": self.inbox.too_large})

    @property
    def dropped(self) -> int:
        return self.inbox.dropped_oldest

    def next(self, max_messages: int = READER_CAPACITY) -> Metrics | None:
        """The next valid message that has arrived, looking at no more than ``max_messages``; or None."""
        for _ in range(max_messages):
            if (item := self.inbox.try_recv_from()) is None:
                break
            self.taken += 1
            try:
                return self._check(*item)
            except ProtocolError as exc:
                self._refused[exc.reason] += 1
                if self._refused[exc.reason] == 1:  # once per reason: a stranger cannot flood the terminal
                    print(f"zenrl: ignoring a bad metrics message ({exc}); further ones of this kind are ignored "
                          "quietly", file=sys.stderr)
        if self.dropped and not self.told_dropped:
            self.told_dropped = True
            print("zenrl: metrics messages arrive faster than they are taken; the oldest are dropped and counted",
                  file=sys.stderr)
        return None

    def _check(self, key: str, payload: bytes) -> Metrics:
        message = decode_metrics(payload, self.run_id)
        if key != self.keys.metrics(message.role, message.source_id):
            raise ProtocolError("wrong_key", "its role and id are not those of its key")
        check_metrics(message, self.limits)
        if self.gate is not None and (reason := self.gate.refusal(message)) is not None:
            raise ProtocolError(reason, f"from {message.role[:20]} {message.source_id[:20]} "
                                        f"({message.host[:64]}:{message.pid})")
        return message

    def undeclare(self) -> None:
        self.inbox.undeclare()


class Sink:
    """What a feed passes records to; ``close`` is called once, with the summary when the run ended with
    one. Only a sink that ``may_stop`` (the user's callback) stops the run, by returning False from
    ``record`` or raising; another's error is said once and the run goes on."""
    name = "a metrics sink"
    may_stop = False

    def record(self, record: MetricsRecord) -> bool | None:
        return None

    def close(self, summary: dict | None) -> None:
        pass


class CallbackSink(Sink):
    """``zenrl.train(callback=fn)``: ``fn(record)`` for every record; False stops the run."""
    name = "callback"
    may_stop = True

    def __init__(self, fn: Callable[[MetricsRecord], object]):
        if not callable(fn):
            raise ConfigError(f"callback must be a function of one record, got {fn!r}")
        self.fn = fn

    def record(self, record: MetricsRecord) -> bool | None:
        return self.fn(record)


class MetricsFeed:
    """A subscription to a run's metrics and the sinks it feeds (see the module's example). Without
    sinks it subscribes to nothing and costs nothing."""

    def __init__(self, sinks=(), limits: MetricsLimits | None = None):
        """``limits``: what the run's metrics can hold (``metrics_limits(config)``)."""
        self.sinks: list[Sink] = [sink for sink in sinks if sink is not None]
        self.limits = limits
        self.sink_errors: Counter[str] = Counter()  # errors of sinks that may not stop the run, by sink
        self.stopped_sinks: list[Sink] = []  # those that asked for the stop: closed, but fed no more
        self.reader: MetricsReader | None = None
        self.session = None  # its own client session, in processes mode
        self.learner_steps: int | None = None
        self.stop_reason: str | None = None  # the stop this feed asked for
        self.error: BaseException | None = None
        self.values_fed = 0  # values of the records passed on
        self.closed = False
        self.gate = MetricsGate()  # the run's sources only, and its own learner once told (expect_learner)

    def expect_learner(self, pid: int | None = None, host: str | None = None) -> None:
        """Take learner-role messages only from the process ``pid`` on ``host`` (by default this one): the
        learner this process started or is (metrics_gate.py says what this does and does not prove)."""
        self.gate.expect_learner(os.getpid() if pid is None else pid, socket.gethostname() if host is None else host)

    def attach(self, session, run_id: str) -> None:
        """Subscribe on ``session``, which the run's roles publish on or reach."""
        if self.sinks and self.reader is None:
            self.reader = MetricsReader(session, run_id, limits=self.limits, gate=self.gate)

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

    def poll(self, stop=None, max_messages: int = POLL_MAX_MESSAGES) -> None:
        """The records that have arrived, to every sink: from at most ``max_messages`` messages, and none
        once ``stop`` is set, so the caller's loop goes on to its stop check whatever arrives. A sink's
        False, or its error, appends its reason to ``stop`` (a ``StopRequested``), as a signal would;
        None: the run is over, nothing to stop."""
        if self.reader is None:
            return
        start = self.reader.taken
        while not stop and (left := max_messages - (self.reader.taken - start)) > 0:
            if (message := self.reader.next(left)) is None:
                break
            record = self._record(message)
            self.values_fed += len(record.values)
            for sink in list(self.sinks):
                try:
                    answer = sink.record(record)
                except Exception as exc:
                    if not sink.may_stop:
                        self._sink_failed(sink, exc)
                        continue
                    self.sinks.remove(sink)  # the run stops cleanly first; raise_for_stop raises it again
                    self._failed(sink.name, exc, stop)
                    continue
                if not sink.may_stop:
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
                             message.timestamp, message.host, message.pid, message.row or "live")

    def _sink_failed(self, sink: Sink, exc: Exception) -> None:
        """A sink that may not stop the run failed on a record: said once for each sink, counted, and the
        run goes on (the sink gets the next record too)."""
        self.sink_errors[sink.name] += 1
        if self.sink_errors[sink.name] == 1:
            print(f"zenrl: {sink.name} failed on a metrics record ({type(exc).__name__}: {str(exc)[:200]}); the "
                  "run goes on, and further failures of it are counted quietly", file=sys.stderr, flush=True)

    def report(self) -> None:
        """One line on what the feed refused or its sinks failed on, if anything."""
        refused = self.reader.refused if self.reader is not None else Counter()
        parts = [f"refused {sum(refused.values())} metrics message(s) the run cannot have sent "
                 f"({', '.join(f'{reason} {n}' for reason, n in sorted(refused.items()))})"] if refused else []
        if self.reader is not None and self.reader.dropped:
            parts.append(f"dropped {self.reader.dropped} metrics message(s) that arrived faster than they were taken")
        parts += [f"{name} failed on {n} record(s)" for name, n in sorted(self.sink_errors.items())]
        if parts:
            print(f"zenrl: {'; '.join(parts)}", file=sys.stderr, flush=True)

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
                self.poll(None, READER_CAPACITY)  # what the inbox holds, and no flood beyond it
            for sink in [*self.sinks, *self.stopped_sinks]:
                try:
                    sink.close(summary)
                except Exception as exc:
                    self.error = self.error or exc
        finally:
            self.report()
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
