"""Which metrics messages a run's sinks take, beyond their values (protocol/metrics_limits.py): only from
the run's sources, only from its own learner where the process knows it, and only a bounded number of
value names per source, so that what a sink writes (TensorBoard's tags, a record's rows) stays bounded
whatever a stranger on the network publishes.

    gate = MetricsGate()
    gate.expect_learner(pid, host)           # the learner this process started (or is)
    reason = gate.refusal(message)           # None: take it; else the reason it is refused, to count

A run has one learner (``metrics/learner/0``) and actors with ids below MAX_ACTORS (watch_view.py's
``source_of``). A learner-role message whose pid and host are not those of the expected learner is
refused: that proves only that the publisher is not the run's learner, or guessed both; Zenoh's
authentication (docs/operations.md) is what keeps a stranger off the network. Each source, per kind of
message (live metrics, each kind of metrics.csv row), gets at most MAX_NAMES_PER_SOURCE distinct value
names: far more than any role publishes, few enough that a flood of new names writes little. And each
source's live metrics pass at most LIVE_PER_S a second, after a burst of LIVE_BURST (a role publishes
them about once a second, and once more as it ends), so a flood from one source writes little too; the
rows are the learner's alone, as many as it writes.
"""
from __future__ import annotations

import time
from collections.abc import Callable

from zenrl.protocol import Metrics
from zenrl.protocol.keys import actor_id_of

from .watch_view import source_of

MAX_NAMES_PER_SOURCE = 128  # distinct value names per source and kind of message
METRICS_PREFIX = "/metrics/"
LIVE_PER_S = 4.0  # a source's live metrics messages a second, in the long run
LIVE_BURST = 10.0  # and at once


def metrics_source(key: str) -> str | None:
    """``key`` when it is a metrics key a source of a run publishes on (``.../metrics/learner/0``,
    ``.../metrics/actor/<id below MAX_ACTORS>``); None for any other, whose messages are never queued."""
    _, found, tail = key.rpartition(METRICS_PREFIX)
    if not found:
        return None
    role, _, source_id = tail.partition("/")
    if (role, source_id) == ("learner", "0") or (role == "actor" and actor_id_of(source_id) is not None):
        return key
    return None


class MetricsGate:
    """The sources and names seen so far, and the learner expected (None until told)."""

    def __init__(self, max_names: int = MAX_NAMES_PER_SOURCE, clock: Callable[[], float] = time.monotonic):
        self.max_names, self.clock = max_names, clock
        self.learner: tuple[int, str] | None = None
        self.names: dict[tuple[object, str], set[str]] = {}
        self.live_tokens: dict[object, tuple[float, float]] = {}  # source -> (tokens left, when counted)

    def expect_learner(self, pid: int, host: str) -> None:
        self.learner = (int(pid), host)

    def refusal(self, message: Metrics) -> str | None:
        """None when ``message`` may pass, and its names are noted; else the reason it may not."""
        source = source_of(message)
        if isinstance(source, str):
            return source
        if message.role == "learner" and self.learner is not None and (message.pid, message.host) != self.learner:
            return "not_the_runs_learner"
        names = self.names.setdefault((source, message.row), set())
        new = message.values.keys() - names
        if len(names) + len(new) > self.max_names:
            return "too_many_names"
        if not message.row and not self._live_token(source):
            return "too_often"
        names |= new
        return None

    def _live_token(self, source) -> bool:
        """Whether ``source`` has a live message left in its bucket (LIVE_BURST, refilled at LIVE_PER_S)."""
        now = self.clock()
        tokens, then = self.live_tokens.get(source, (LIVE_BURST, now))
        tokens = min(LIVE_BURST, tokens + (now - then) * LIVE_PER_S)
        if tokens < 1.0:
            self.live_tokens[source] = (tokens, now)
            return False
        self.live_tokens[source] = (tokens - 1.0, now)
        return True
