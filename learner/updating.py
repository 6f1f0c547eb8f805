"""The learner's updates: when the updater's next one is due, running it, and what it sends out (the new
weights, and the credit its consumed chunks free)::

    updating = Updating(updater, stats, credit, roster.live_ids, outbox, write_row, interrupted, clock, busy,
                        stall_s=STALL_S)  # None: no wall-clock stall (the in-process lockstep)
    updating.take(chunk)                 # an admitted chunk: observed, its credit received, ready updates run
    updating.stalled(timers.last_chunk)  # an update on a partial batch, when none came for stall_s or none can
    updating.resend()                    # the heartbeat: the newest weights and the credit again
"""
from __future__ import annotations

import sys
from collections.abc import Callable, Sequence

from zenrl.algos.algorithm import Updater
from zenrl.protocol import spans
from zenrl.protocol.credit import CreditLedger

from .outbox import Outbox
from .stats import BusyClock, RunStats

STALL_S = 2.0  # no chunk for this long: update on a partial on-policy batch instead of waiting


def partial_batch_waits(live_ids: Callable[[], list[int]], lockstep_actors: Sequence[int] | None
                        ) -> tuple[Callable[[], list[int]], float | None]:
    """What a partial on-policy batch waits for (``Updating``'s ``live_ids`` and ``stall_s``). The actors of
    an in-process lockstep (``lockstep_actors``, all the run has, each sending a chunk only when the
    lockstep says) until every one of them has its whole credit window here, never for STALL_S on the
    clock, so that a loaded machine cannot change a seeded run. Otherwise (None) the actors alive by
    their liveliness tokens (``live_ids``), or STALL_S without a chunk (an actor died)."""
    if lockstep_actors is None:
        return live_ids, STALL_S
    return (lambda: list(lockstep_actors)), None


class Updating:
    """Runs the updater's updates as they come due, each one's row written (``write_row``), its weights
    broadcast when the updater says so and the credit of the chunks it consumed released. Once
    ``interrupted`` says a stop was asked, no update starts. ``busy`` counts the seconds of a stalled
    update and of a heartbeat (the loop counts the rest, around each chunk it hands over). ``live_ids``
    gives the actors that can still send chunks. ``stall_s``: the seconds of ``clock`` without a chunk
    after which a partial batch is updated on; None for none, where chunks come only when a driver says
    (the in-process lockstep), so that how busy the machine is cannot change the run."""

    def __init__(self, updater: Updater, stats: RunStats, credit: CreditLedger, live_ids: Callable[[], list[int]],
                 outbox: Outbox, write_row: Callable[[dict], None], interrupted: Callable[[], bool],
                 clock: Callable[[], float], busy: BusyClock, stall_s: float | None):
        self.updater, self.stats, self.credit, self.live_ids, self.outbox = updater, stats, credit, live_ids, outbox
        self.write_row, self.interrupted, self.clock, self.busy = write_row, interrupted, clock, busy
        self.stall_s = stall_s

    def take(self, chunk) -> None:
        """An admitted chunk: the updater observes it (one it drops is counted), its credit is received, and
        every update it makes ready runs."""
        if self.updater.observe(chunk, self.stats.version):
            self.stats.dropped_chunks += 1
        self.credit.receive(chunk.actor_id, chunk.seq)
        while self.updater.ready() and not self.interrupted():
            self._update()
        self._release_consumed()

    def stalled(self, last_chunk: float) -> None:
        """An update on a partial batch, when no chunk has come since ``last_chunk`` for ``stall_s`` or none
        can come."""
        waited = self.stall_s is not None and self.clock() - last_chunk > self.stall_s
        if (waited or self._every_live_actor_at_its_window()) \
                and not self.interrupted() and self.updater.ready(stalled=True):
            with self.busy():
                self._update()
                self._release_consumed()

    def resend(self) -> None:
        """The newest weights and the credit again (the heartbeat: late joiners and lost samples catch up),
        counted as busy."""
        with self.busy():
            self.outbox.resend_weights()
            self.publish_progress()

    def broadcast_weights(self) -> None:
        self.outbox.weights(self.stats.version, self.stats.env_steps, self.updater.policy)

    def publish_progress(self) -> None:
        self.outbox.progress(self.stats.version, self.stats.env_steps, self.credit)

    def _update(self) -> None:
        started = self.clock()
        with spans.span("update"):  # what its gradient steps leave of it: batching, normaliser, metrics
            metrics = self.updater.update()
        if self.interrupted():
            print(f"zenrl learner: a stop came during update {self.stats.updates + 1}; it ended at its next "
                  f"gradient step, {self.clock() - started:.1f} s in, and the checkpoint and summary follow",
                  file=sys.stderr, flush=True)
        self.stats.updated(metrics)
        self.write_row(self.stats.row("update", metrics))
        if self.updater.weights_due:
            self.stats.version += 1
            self.broadcast_weights()

    def _every_live_actor_at_its_window(self) -> bool:
        """Whether no chunk can come until the learner consumes: every live actor has a full credit
        window here, unconsumed. A batch takes a share from each of ``--actors`` actors, so with fewer of
        them alive (one restarting, or not all started) it cannot fill, and waiting ``stall_s`` for each
        update would leave the learner idle most of the time."""
        live = self.live_ids()
        return bool(live) and all(self.credit.at_window(a) for a in live)

    def _release_consumed(self) -> None:
        if self.credit.release(self.updater.holding):
            self.publish_progress()
