"""The learner process: validated chunks in, updates, versioned weights out.

    loop = LearnerLoop(cfg, algorithm, session, run_dir)   # resume=True continues from checkpoint.pt
    while not loop.done():
        loop.poll(max_wait_s=0.05)   # drain chunks, update, broadcast, log, checkpoint now and then
    summary = loop.finish(cfg.mode, cfg.actors, stopped_by=None)   # stop actors, evaluate greedily,
                                     # write checkpoint.pt and summary.json (stopped_by: a signal's name)

The learning itself belongs to the algorithm's learning half; this loop only moves data between the
parts that keep the rest: which chunks it takes (admission), the actors (roster), the run's statistics
(stats), what it publishes (outbox), the progress line (progress) and the checkpoint (checkpoints).
"""
from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from zenrl.actors.envs import env_info
from zenrl.actors.evaluate import greedy_episodes
from zenrl.algos import Algorithm, TrainConfig
from zenrl.algos.base import never
from zenrl.protocol import keys_for
from zenrl.protocol.credit import CreditLedger, credit_window
from zenrl.protocol.session import BoundedInbox

from .admission import Admission, actor_of_key, chunk_limits
from .best import BEST, BestPolicy, final_evaluation
from .checkpoints import CHECKPOINT, VISITED, checkpoint_state, read_checkpoint, restore, seeded_learner
from .hints import resume_advice
from .outbox import Outbox
from .progress import ProgressLine
from .roster import NO_ACTORS_S, Roster
from .run_files import FailedWrites, MetricsLog, RunFilesNotWritten, os_reason, save_checkpoint, write_json
from .stats import BusyClock, RunStats
from .visited import VisitedStates

HEARTBEAT_S = 0.5  # weights and progress are re-sent this often, so late joiners and lost samples catch up
JOIN_RESEND_S = 0.05  # and at once when an actor joins, but never more often than this
STALL_S = 2.0  # no chunk for this long: update on a partial on-policy batch instead of waiting
METRICS_S = 1.0  # the learner's metrics message goes out this often


@dataclass
class Timers:
    """When the loop last did each of its periodic jobs (on the loop's clock), and the env steps at which
    the next --eval-every evaluation is due::

        if now - timers.last_heartbeat >= HEARTBEAT_S:
            ...; timers.last_heartbeat = now
    """
    last_chunk: float
    last_checkpoint: float
    last_heartbeat: float = 0.0
    joins_heard: int = 0  # the roster's count of actors that joined, at the last heartbeat
    last_metrics: float = 0.0
    next_eval: int = 0


def eval_due_after(every: int, env_steps: int) -> int:
    """The env steps of the first --eval-every evaluation after ``env_steps`` (0: none)."""
    return (env_steps // every + 1) * every if every else 0


class LearnerLoop:
    """One learner's run (see the module's example): ``poll`` admits chunks, feeds the algorithm and
    broadcasts its weights, then does the periodic work (a stalled update, checkpoint, heartbeat,
    metrics, evaluation, progress line); ``finish`` ends the run."""

    def __init__(self, cfg: TrainConfig, algorithm: Algorithm, session, run_dir: Path, chunk_queue: int = 256,
                 resume: bool = False, no_actors_s: float | None = NO_ACTORS_S,
                 interrupted: Callable[[], bool] = never, clock: Callable[[], float] = time.monotonic):
        """``no_actors_s``: end the run when actors were seen and none has been alive for this long
        (None: wait for them forever). ``interrupted``: whether a stop was asked (the run's StopRequested);
        once it says so, the update in progress ends at its next gradient step and no other starts.
        ``clock``: the seconds the loop's deadlines and periodic jobs count (a test passes its own, so
        what is due does not depend on how busy the machine is)."""
        self.cfg, self.run_dir, self.clock = cfg, Path(run_dir), clock
        self.keys = keys_for(cfg.run_id)
        info = env_info(cfg.env_id, cfg.env_kwargs_dict)
        limits = chunk_limits(cfg, info)
        self.learner = seeded_learner(cfg, algorithm)
        self.interrupted = self.learner.interrupted = interrupted
        self.credit = CreditLedger(credit_window(algorithm.chunks_per_update(cfg), cfg.actors, cfg.lead_chunks))
        self.inbox = BoundedInbox(session, self.keys.all_traj, chunk_queue, limits.max_bytes,
                                  source=actor_of_key(self.keys.prefix + "/traj/"))
        self.admission = Admission(limits, self.credit, self.inbox)
        self.outbox = Outbox(session, self.keys, cfg.run_id)
        self.visited = VisitedStates(cfg.visited_sample, info.obs_dim, seed=cfg.seed)
        checkpoint = read_checkpoint(self.run_dir / CHECKPOINT) if resume else None
        self.writes = FailedWrites(self.run_dir)
        self.best = BestPolicy(self.run_dir, cfg, resume)
        try:
            self.log = MetricsLog(self.run_dir / "metrics.csv", self.learner.metric_names, failures=self.writes,
                                  keep_until_env_steps=checkpoint["counters"]["env_steps"] if checkpoint else None)
        except OSError as exc:
            raise RunFilesNotWritten(f"cannot write metrics.csv in {self.run_dir}: {os_reason(exc)}") from None
        self.checkpointed_env_steps = checkpoint["counters"]["env_steps"] if checkpoint else None
        self.stats = RunStats(info.reward_threshold)
        self.roster = Roster(session, self.keys, self.stats, no_actors_s)
        self.timers = Timers(last_chunk=self.clock(), last_checkpoint=self.clock())
        if checkpoint:
            restore(checkpoint, cfg, self.learner, self.stats, self.visited, self.run_dir)
        self.progress_line = ProgressLine(cfg, algorithm.headline_metrics, self.stats, self.roster, self.clock())
        self.busy = BusyClock()
        self.timers.next_eval = eval_due_after(cfg.eval_every, self.stats.env_steps)
        self.broadcast_weights()
        self.publish_progress()

    # What callers watch most, read-only (every statistic is in self.stats)
    env_steps = property(lambda self: self.stats.env_steps)
    version = property(lambda self: self.stats.version, doc="The newest weights' version.")
    updates = property(lambda self: self.stats.updates)

    def poll(self, max_wait_s: float = 0.0, max_chunks: int = 64, stop=None) -> int:
        """Handle up to ``max_chunks`` waiting chunks, and none once the run is done or ``stop`` (a
        ``StopRequested``) is true; wait up to ``max_wait_s`` for the first. A done or stopped run takes no
        more, so that it ends where its budget, its solve or its stop says, not after training on
        whatever the queue still holds. The timed jobs (heartbeat,
        metrics, checkpoint, evaluation, progress line) run between chunks when they are due, so a
        queue that never empties does not hold them back."""
        deadline = self.clock() + max_wait_s
        handled = 0
        while handled < max_chunks and not self.done() and not stop:
            item = self.inbox.try_recv_from()
            if item is None:
                if handled or self.clock() >= deadline:
                    break
                time.sleep(0.0005)
                continue
            with self.busy():
                self.handle(item[1], source=item[0])
            handled += 1
            self.timers.last_chunk = self.clock()
            self._timed_jobs(self.timers.last_chunk)  # due by time, however full the queue
        self._stalled_update()
        self._timed_jobs(self.clock())
        return handled

    def poll_until_handled(self, actor_id: int, seq: int, timeout_s: float) -> None:
        """Poll until chunk ``seq`` of ``actor_id`` has been handled (the in-process lockstep)."""
        deadline = self.clock() + timeout_s
        while self.credit.received.get(actor_id, -1) < seq and not self.done():  # once done, poll takes no more
            if self.clock() > deadline:
                raise TimeoutError(f"chunk {seq} of actor {actor_id} was not handled within {timeout_s:.0f} s "
                                   f"(rejected so far: {self.rejections() or 'none'})")
            self.poll(max_wait_s=0.001, max_chunks=1)

    def handle(self, payload: bytes, source: int | None = None) -> None:
        """Take one chunk; ``source`` is the actor id of the key it came on, which it must claim."""
        if (chunk := self.admission.admit(payload, source, self.stats.version)) is None:
            return
        self.stats.take(chunk)
        self.roster.heard_from(chunk.actor_id)
        self.visited.add(chunk.observations[:-1].reshape(-1, self.admission.limits.obs_dim), self.stats.env_steps)
        self.stats.add_episodes(chunk.episode_returns, chunk.episode_lengths, self.write_row)
        if self.learner.observe(chunk, self.stats.version):
            self.stats.dropped_chunks += 1
        self.credit.receive(chunk.actor_id, chunk.seq)
        while self.learner.ready() and not self.interrupted():
            self._update()
        self._release_consumed()

    def _update(self) -> None:
        started = time.monotonic()
        metrics = self.learner.update()
        if self.interrupted():
            print(f"zenrl learner: a stop came during update {self.stats.updates + 1}; it ended at its next "
                  f"gradient step, {time.monotonic() - started:.1f} s in, and the checkpoint and summary follow",
                  file=sys.stderr, flush=True)
        self.stats.updated(metrics)
        self.write_row(self.stats.row("update", metrics))
        if self.learner.weights_due:
            self.stats.version += 1
            self.broadcast_weights()

    def _every_live_actor_at_its_window(self) -> bool:
        """Whether no chunk can come until the learner consumes: every live actor has a full credit
        window here, unconsumed. A batch takes a share from each of ``--actors`` actors, so with fewer of
        them alive (one restarting, or not all started) it cannot fill, and waiting STALL_S for each
        update would leave the learner idle most of the time."""
        live = self.roster.live_ids()
        return bool(live) and all(self.credit.at_window(a) for a in live)

    def _release_consumed(self) -> None:
        if self.credit.release(self.learner.holding):
            self.publish_progress()

    def _stalled_update(self) -> None:
        """An update on a partial batch, when no chunk has come for STALL_S or none can come."""
        if (self.clock() - self.timers.last_chunk > STALL_S or self._every_live_actor_at_its_window()) \
                and not self.interrupted() and self.learner.ready(stalled=True):
            with self.busy():
                self._update()
                self._release_consumed()

    def _timed_jobs(self, now: float) -> None:
        """Checkpoint, heartbeat, metrics, evaluation and progress line, each when its interval is up."""
        timers = self.timers
        if self.cfg.checkpoint_every and now - timers.last_checkpoint >= self.cfg.checkpoint_every:
            self.save_checkpoint()
        # An actor that has just joined gets the weights and progress at once, not at the next beat (but
        # tokens that come and go, a stranger's say, cannot make the learner resend more often than this)
        joins, since = self.roster.joins, now - timers.last_heartbeat
        if since >= HEARTBEAT_S or (joins != timers.joins_heard and since >= JOIN_RESEND_S):
            with self.busy():
                self.outbox.resend_weights()
                self.publish_progress()
            timers.last_heartbeat, timers.joins_heard = now, joins
        if now - timers.last_metrics >= METRICS_S:
            self.outbox.metrics(self.live_values())
            timers.last_metrics = now
        if self.cfg.eval_every and self.stats.env_steps >= timers.next_eval:
            self.evaluate_now()
        if self.progress_line.due(now):
            self.progress_line.print(now)

    def evaluate_now(self) -> None:
        """A greedy evaluation during training (--eval-every), logged as a kind=eval row of metrics.csv,
        and the policy kept as best.pt when it is the best so far. The same evaluation episodes every
        time, so the curve compares policies, not luck."""
        cfg = self.cfg
        returns = greedy_episodes(self.learner.policy, cfg.env_id, cfg.eval_every_episodes, cfg.seed,
                                  cfg.env_kwargs_dict, selection=True).returns
        self.stats.last_eval = float(returns.mean())
        self.write_row(self.stats.row("eval", {"eval_mean": self.stats.last_eval, "eval_std": float(returns.std())}))
        if self.best.consider(self.stats.last_eval, self.stats.env_steps,
                              lambda: checkpoint_state(cfg, self.learner, self.stats)):
            if self.best.failed is not None:
                self.writes.failed(BEST, self.best.failed, "training goes on; the next better evaluation tries again")
            else:
                self.writes.written(BEST)
        self.timers.next_eval = eval_due_after(cfg.eval_every, self.stats.env_steps)

    def write_row(self, row: dict) -> None:
        """A metrics.csv row, written and published as it is (a callback, a TensorBoard writer, zenrl
        record get every one)."""
        self.log.write(row)
        self.outbox.row(row)

    def live_values(self) -> dict[str, float]:
        """What the learner's metrics messages carry, with the chunks waiting in its inbox."""
        values = self.stats.live_values(len(self.roster.actors_alive), len(self.roster.silent_actors()),
                                        self.rejections(), self.inbox.dropped_oldest, self.learner.skipped_updates)
        return {**values, "inbox_chunks": len(self.inbox)}

    def rejections(self) -> dict[str, int]:
        """Messages refused, by reason: chunks (the admission's), and liveliness tokens that no actor declared."""
        bad_tokens = {"bad_token": self.roster.bad_tokens} if self.roster.bad_tokens else {}
        return dict(sorted({**self.admission.rejections(), **bad_tokens}.items()))

    def done(self) -> bool:
        return (self.stats.env_steps >= self.cfg.steps
                or (self.cfg.stop_when_solved and self.stats.solved_wall_s is not None) or self.roster.abandoned())

    def broadcast_weights(self) -> None:
        self.outbox.weights(self.stats.version, self.stats.env_steps, self.learner.policy)

    def publish_progress(self) -> None:
        self.outbox.progress(self.stats.version, self.stats.env_steps, self.credit)

    def stop_actors(self, reason: str = "done") -> None:
        self.outbox.stop(reason)

    def save_checkpoint(self) -> bool:
        """metrics.csv's waiting rows, checkpoint.pt and visited.npz, as the --checkpoint-every timer asks.
        A file that cannot be written is said (once for each file and reason) and tried again at the next
        checkpoint, and training goes on; False then."""
        self.timers.last_checkpoint = self.clock()
        failed = self._write_checkpoint(self.log.flush())
        then = {"metrics.csv": f"its rows wait in memory, and {CHECKPOINT} waits for them; training goes on and tries "
                               "again at the next checkpoint"}
        for name, exc in failed.items():
            self.writes.failed(name, exc, then.get(name, "training goes on and tries again at the next checkpoint"))
        skipped = {CHECKPOINT} if "metrics.csv" in failed else set()  # not tried: it waits for the rows
        for name in {"metrics.csv", CHECKPOINT, VISITED} - set(failed) - skipped:
            self.writes.written(name)
        return not failed

    def _write_checkpoint(self, metrics_error: OSError | None) -> dict[str, OSError]:
        """checkpoint.pt, once metrics.csv holds every row up to it (a resume keeps exactly those), and
        visited.npz; {file: error} of those that could not be written, metrics.csv's included."""
        failed = {}
        if metrics_error is not None:
            failed["metrics.csv"] = metrics_error
        else:
            try:
                save_checkpoint(self.run_dir / CHECKPOINT, checkpoint_state(self.cfg, self.learner, self.stats))
                self.checkpointed_env_steps = self.stats.env_steps
            except OSError as exc:
                failed[CHECKPOINT] = exc
        try:
            self.visited.save(self.run_dir / VISITED)
        except OSError as exc:
            failed[VISITED] = exc
        return failed

    def finish(self, mode: str, actors: int, stopped_by: str | None = None) -> dict:
        """Stop the actors, save the checkpoint, evaluate the greedy policy and write summary.json.
        ``mode`` and ``actors`` say how the run ran; ``stopped_by``, what stopped it early (a signal).
        Files that cannot be written (a full disk) do not stop the others: RunFilesNotWritten names them
        at the end, after summary.json is written if it can be."""
        cfg = self.cfg
        self.outbox.metrics(self.live_values())  # the run's last state, for zenrl watch, record and the sinks
        self.stop_actors()
        wall_s, busy_fraction = self.stats.wall_s, self.busy.fraction
        self.progress_line.end()
        failed = self._write_checkpoint(self.log.close())
        if cfg.progress_every and cfg.eval_episodes:
            print(f"zenrl: evaluating the greedy policy over {cfg.eval_episodes} episodes ...", flush=True)
        evaluation = greedy_episodes(self.learner.policy, cfg.env_id, cfg.eval_episodes, cfg.seed, cfg.env_kwargs_dict)
        run = {"algo": cfg.algo, "env_id": cfg.env_id, "seed": cfg.seed, "mode": mode, "actors": actors,
               "run_id": cfg.run_id, "run_dir": str(self.run_dir)}
        counts = {"rejected": self.rejections(), "queue_dropped": self.inbox.dropped_oldest,
                  "skipped_updates": self.learner.skipped_updates}
        summary = self.stats.summary(run, stopped_by or self.roster.ended_because, evaluation, wall_s,
                                     busy_fraction, counts)
        summary["best"] = self.best.summary(final_evaluation(self.learner.policy, cfg))
        try:
            write_json(self.run_dir / "summary.json", summary)
        except OSError as exc:
            failed["summary.json"] = exc
        if failed:
            raise RunFilesNotWritten(self._unwritten(failed))
        return summary

    def _unwritten(self, failed: dict[str, OSError]) -> str:
        """What the end of a run could not write, and what the run directory holds instead."""
        names = ", ".join(f"{name} ({os_reason(exc)})" for name, exc in failed.items())
        if CHECKPOINT in failed or "metrics.csv" in failed:
            kept = (f"{CHECKPOINT} there holds the run at {self.checkpointed_env_steps:,} env steps of "
                    f"{self.stats.env_steps:,}: " if self.checkpointed_env_steps is not None else "")
        else:
            kept = f"{CHECKPOINT} holds the run at {self.stats.env_steps:,} env steps: "
        summary = "" if "summary.json" in failed else "; summary.json is written"
        return f"{self.run_dir}: could not write {names}{summary}; {kept}" \
               f"{resume_advice(self.run_dir, self.checkpointed_env_steps)}"
