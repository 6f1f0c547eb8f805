"""The learner process: validated chunks in, updates, versioned weights out.

    loop = LearnerLoop(cfg, algorithm, session, run_dir)   # resume=True continues from checkpoint.pt
    while not loop.done():
        loop.poll(max_wait_s=0.05)   # drain chunks, update, broadcast, log, checkpoint now and then
    summary = loop.finish(cfg.mode, cfg.actors, stopped_by=None)   # stop actors, evaluate greedily,
                                     # write checkpoint.pt and summary.json (stopped_by: a signal's name)

The learning itself belongs to the algorithm's updater (its learning half); this loop only moves data
between the parts that keep the rest: which chunks it takes (admission), the actors (roster), the run's
statistics (stats), when it updates and what each update sends out (updating), what it publishes
(outbox), the progress line (progress), the checkpoint (checkpoint_writer), the evaluations during
training (evaluations) and the run's end (end_of_run).
"""
from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from zenrl.actors.envs import env_info
from zenrl.algos import Algorithm, TrainConfig
from zenrl.algos.base import never
from zenrl.protocol import keys_for, spans
from zenrl.protocol.credit import CreditLedger, credit_window
from zenrl.protocol.session import BoundedInbox

from .admission import Admission, actor_of_key, chunk_limits
from .best import BestPolicy
from .checkpoint_writer import CheckpointWriter
from .checkpoints import read_checkpoint, restore, seeded_updater
from .end_of_run import EndOfRun
from .evaluations import PeriodicEvaluations
from .metrics_log import open_metrics_log
from .outbox import Outbox
from .progress import ProgressLine
from .roster import NO_ACTORS_S, Roster
from .run_files import CHECKPOINT, FailedWrites
from .stats import BusyClock, RunStats
from .updating import Updating, partial_batch_waits
from .visited import VisitedStates

HEARTBEAT_S = 0.5  # weights and progress are re-sent this often, so late joiners and lost samples catch up
JOIN_RESEND_S = 0.05  # and at once when an actor joins, but never more often than this
METRICS_S = 1.0  # the learner's metrics message goes out this often


@dataclass
class Timers:
    """When the loop last did each of its periodic jobs, on the loop's clock::

        if timers.heartbeat_due(now, roster.joins):
            outbox.resend_weights(); ...
    """
    last_chunk: float
    last_heartbeat: float = 0.0
    joins_heard: int = 0  # the roster's count of actors that joined, at the last heartbeat
    last_metrics: float = 0.0

    def heartbeat_due(self, now: float, joins: int) -> bool:
        """Whether the weights and progress go out again at ``now`` (counted as sent when True): every
        HEARTBEAT_S, and at once when an actor has joined since (``joins``: the roster's count), but
        tokens that come and go, a stranger's say, cannot make the learner resend more often than
        JOIN_RESEND_S."""
        since = now - self.last_heartbeat
        if since >= HEARTBEAT_S or (joins != self.joins_heard and since >= JOIN_RESEND_S):
            self.last_heartbeat, self.joins_heard = now, joins
            return True
        return False

    def metrics_due(self, now: float) -> bool:
        """Whether the learner's metrics message goes out at ``now`` (counted as sent when True)."""
        if now - self.last_metrics >= METRICS_S:
            self.last_metrics = now
            return True
        return False


class LearnerLoop:
    """One learner's run (see the module's example), wiring its parts together; ``poll`` runs this loop::

        for source, payload in inbox:                        # until the run is done or stopped
            chunk = admission.admit(payload, source, version)   # None: refused, and counted
            stats.take(chunk); roster.heard_from(chunk.actor_id); visited.add(...)
            updating.take(chunk)   # observed; each update it makes ready runs and sends its weights and credit
            if checkpoints.due(now): checkpoints.save()       # and the heartbeat, metrics, evaluations,
                                                              # progress line, each when due on the clock

    and ``finish`` ends it: the actors stopped, then ``end.finish`` (the last checkpoint, the greedy
    evaluation, summary.json)."""

    def __init__(self, cfg: TrainConfig, algorithm: Algorithm, session, run_dir: Path, chunk_queue: int = 256,
                 resume: bool = False, no_actors_s: float | None = NO_ACTORS_S,
                 interrupted: Callable[[], bool] = never, clock: Callable[[], float] = time.monotonic,
                 lockstep_actors: Sequence[int] | None = None):
        """``no_actors_s``: end the run when actors were seen and none has been alive for this long
        (None: wait for them forever). ``interrupted``: whether a stop was asked (the run's StopRequested);
        once it says so, the update in progress ends at its next gradient step and no other starts.
        ``clock``: the seconds the loop's deadlines and periodic jobs count (a test passes its own, so
        what is due does not depend on how busy the machine is). ``lockstep_actors``: the ids of an
        in-process lockstep's actors (``launch/lockstep.py``), or None; what a partial batch waits for
        (``partial_batch_waits``)."""
        self.cfg, self.run_dir, self.clock = cfg, Path(run_dir), clock
        self.keys = keys_for(cfg.run_id)
        info = env_info(cfg.env_id, cfg.env_kwargs_dict)
        limits = chunk_limits(cfg, info)
        self.updater = seeded_updater(cfg, algorithm)
        self.updater.interrupted = interrupted
        self.credit = CreditLedger(credit_window(algorithm.chunks_per_update(cfg), cfg.actors, cfg.lead_chunks))
        self.inbox = BoundedInbox(session, self.keys.all_traj, chunk_queue, limits.max_bytes,
                                  source=actor_of_key(self.keys.prefix + "/traj/"))
        self.admission = Admission(limits, self.credit, self.inbox)
        self.outbox = Outbox(session, self.keys, cfg.run_id)
        self.visited = VisitedStates(cfg.visited_sample, info.obs_dim, seed=cfg.seed)
        checkpoint = read_checkpoint(self.run_dir / CHECKPOINT) if resume else None
        self.writes = FailedWrites(self.run_dir)
        self.best = BestPolicy(self.run_dir, cfg, resume)
        checkpointed_env_steps = checkpoint["counters"]["env_steps"] if checkpoint else None
        self.log = open_metrics_log(self.run_dir, self.updater.metric_names, self.writes, checkpointed_env_steps,
                                    clock)
        self.stats = RunStats(info.reward_threshold, clock)
        self.roster = Roster(session, self.keys, self.stats, no_actors_s)
        self.timers = Timers(last_chunk=self.clock())
        self.checkpoints = CheckpointWriter(cfg, self.run_dir, self.updater, self.stats, self.visited, self.log,
                                            self.writes, self.clock, checkpointed_env_steps)
        if checkpoint:
            restore(checkpoint, cfg, self.updater, self.stats, self.visited, self.run_dir)
        self.progress_line = ProgressLine(cfg, algorithm.headline_metrics, self.stats, self.roster)
        self.busy = BusyClock()
        live_ids, stall_s = partial_batch_waits(self.roster.live_ids, lockstep_actors)
        self.updating = Updating(self.updater, self.stats, self.credit, live_ids, self.outbox, self.write_row,
                                 interrupted, clock, self.busy, stall_s)
        self.evaluations = PeriodicEvaluations(cfg, self.best, self.writes, self.stats.env_steps)
        self.end = EndOfRun(cfg, self.run_dir, self.checkpoints, self.best)
        self.updating.broadcast_weights()
        self.updating.publish_progress()

    # What callers watch most, read-only (every statistic is in self.stats)
    env_steps = property(lambda self: self.stats.env_steps)
    version = property(lambda self: self.stats.version, doc="The newest weights' version.")
    updates = property(lambda self: self.stats.updates)

    def poll(self, max_wait_s: float = 0.0, max_chunks: int = 64, stop=None) -> int:
        """Handle up to ``max_chunks`` waiting chunks, and none once the run is done or ``stop`` (a
        ``StopRequested``) is true; wait up to ``max_wait_s`` for the first. A done or stopped run takes no
        more, so that it ends where its budget, its solve or its stop says, not after training on
        whatever the queue still holds. The timed jobs (heartbeat, metrics, checkpoint, evaluation,
        progress line) run between chunks when they are due, so a queue that never empties does not hold
        them back."""
        deadline = self.clock() + max_wait_s
        handled = 0
        while handled < max_chunks and not self.done() and not stop:
            item = self.inbox.try_recv_from()
            if item is None:
                if handled or self.clock() >= deadline:
                    break
                time.sleep(0.0005)
                continue
            with self.busy(), spans.span("chunk bookkeeping"):  # what decode, update and files leave of it
                self.handle(item[1], source=item[0])
            handled += 1
            self.timers.last_chunk = self.clock()
            self._timed_jobs(self.timers.last_chunk)  # due by time, however full the queue
        self.updating.stalled(self.timers.last_chunk)
        self._timed_jobs(self.clock())
        return handled

    def handle(self, payload: bytes, source: int | None = None) -> None:
        """Take one chunk; ``source`` is the actor id of the key it came on, which it must claim."""
        with spans.span("decode"):
            chunk = self.admission.admit(payload, source, self.stats.version)
        if chunk is None:
            return
        self.stats.take(chunk)
        self.roster.heard_from(chunk.actor_id)
        self.visited.add(chunk.observations[:-1].reshape(-1, self.admission.limits.obs_dim), self.stats.env_steps)
        self.stats.add_episodes(chunk.episode_returns, chunk.episode_lengths, self.write_row)
        self.updating.take(chunk)

    def _timed_jobs(self, now: float) -> None:
        """Checkpoint, heartbeat, metrics, evaluation and progress line, each when its interval is up."""
        with spans.span("metrics and files"):  # the heartbeat's own seconds go to "broadcast"
            if self.checkpoints.due(now):
                self.checkpoints.save()
            if self.timers.heartbeat_due(now, self.roster.joins):  # an actor that has just joined, at once
                self.updating.resend()
            if self.timers.metrics_due(now):
                self.outbox.metrics(self.live_values())
            if self.evaluations.due(self.stats.env_steps):
                self.evaluations.run(self.updater, self.stats, self.write_row)
            if self.progress_line.due(now):
                self.progress_line.print(now)

    def write_row(self, row: dict) -> None:
        """A metrics.csv row, written and published as it is (a callback, a TensorBoard writer, zenrl
        record get every one)."""
        with spans.span("metrics and files"):
            self.log.write(row)
            self.outbox.row(row)

    def live_values(self) -> dict[str, float]:
        """What the learner's metrics messages carry, with the chunks waiting in its inbox."""
        values = self.stats.live_values(len(self.roster.actors_alive), len(self.roster.silent_actors()),
                                        self.rejections(), self.inbox.dropped_oldest, self.updater.skipped_updates)
        return {**values, "inbox_chunks": len(self.inbox)}

    def rejections(self) -> dict[str, int]:
        """Messages refused, by reason: chunks (the admission's), and liveliness tokens that no actor declared."""
        bad_tokens = {"bad_token": self.roster.bad_tokens} if self.roster.bad_tokens else {}
        return dict(sorted({**self.admission.rejections(), **bad_tokens}.items()))

    def done(self) -> bool:
        return (self.stats.env_steps >= self.cfg.steps
                or (self.cfg.stop_when_solved and self.stats.solved_wall_s is not None) or self.roster.abandoned())

    def stop_actors(self, reason: str = "done") -> None:
        self.outbox.stop(reason)

    def finish(self, mode: str, actors: int, stopped_by: str | None = None) -> dict:
        """Stop the actors, then save the checkpoint, evaluate the greedy policy and write summary.json
        (``EndOfRun.finish``: RunFilesNotWritten names the files that could not be written). ``mode`` and
        ``actors`` say how the run ran; ``stopped_by``, what stopped it early (a signal)."""
        self.outbox.metrics(self.live_values())  # the run's last state, for zenrl watch, record and the sinks
        self.stop_actors()
        wall_s, busy_fraction = self.stats.wall_s, self.busy.fraction
        self.progress_line.end()
        return self.end.finish(self.updater, self.stats, mode, actors, wall_s, busy_fraction, self.log.close(),
                               lambda: stopped_by or self.roster.ended_because, self._end_counts)

    def _end_counts(self) -> dict:
        return {"rejected": self.rejections(), "queue_dropped": self.inbox.dropped_oldest,
                "skipped_updates": self.updater.skipped_updates}
