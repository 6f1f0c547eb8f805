"""The learner process: validated chunks in, updates, versioned weights out.

    loop = LearnerLoop(cfg, algorithm, session, run_dir)   # resume=True continues from checkpoint.pt
    while not loop.done():
        loop.poll(max_wait_s=0.05)   # drain chunks, update, broadcast, log, checkpoint now and then
    summary = loop.finish()          # stop actors, evaluate greedily, write checkpoint.pt and summary.json

The learning itself belongs to the algorithm's learning half; this loop only
moves data, keeps counters and writes the run's files.
"""
from __future__ import annotations

import os
import resource
import socket
import sys
import time
from collections import Counter, deque
from collections.abc import Callable
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import torch
import zenoh

from zenrl.actors.envs import SOLVE_WINDOW, env_info
from zenrl.actors.evaluate import evaluate_greedy
from zenrl.algos import Algorithm, TrainConfig
from zenrl.protocol import (ChunkLimits, Metrics, Progress, ProtocolError, Stop, Weights, decode_chunk, encode_metrics,
                            encode_progress, encode_stop, encode_weights, keys_for)
from zenrl.protocol.codec import MAX_ACTORS
from zenrl.protocol.credit import CreditLedger, credit_window
from zenrl.protocol.session import BoundedInbox, metrics_publisher, reliable_publisher

from .checkpoints import CHECKPOINT, VISITED, seeded_learner
from .run_files import MetricsLog, load_checkpoint, save_checkpoint, write_json
from .visited import VisitedStates, load_visited

HEARTBEAT_S = 0.5  # weights and progress are re-sent this often, so late joiners and lost samples catch up
SILENT_S = 5.0  # an alive actor that sent nothing for this long is reported as silent
STALL_S = 2.0  # no chunk for this long: update on a partial on-policy batch instead of waiting
# Once actors have been seen, none alive for this long ends the run: a supervisor restarts a dead actor
# within seconds (its backoff is at most 8 s, plus ~5 s to start), so this long means none will come.
NO_ACTORS_S = 60.0
# An actor's chunks arrive in order, with gaps only where some were lost or dropped, which is at most its
# credit window (tens of chunks). A larger jump ahead of what the learner has of it is refused.
MAX_SEQ_JUMP = 4096
def actor_of_key(prefix: str) -> Callable[[str], int | None]:
    """The actor id a trajectory key names (``<prefix>/traj/<id>``), or None for a key no actor publishes on."""
    def source(key: str) -> int | None:
        name = key.rsplit("/", 1)[-1]
        if not key.startswith(prefix) or not (name.isascii() and name.isdigit() and len(name) <= 4):
            return None
        actor = int(name)
        return actor if actor < MAX_ACTORS and str(actor) == name else None
    return source


def peak_rss_mb() -> float:
    """This process's peak resident memory (Linux reports ru_maxrss in KiB)."""
    return round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)


class LearnerLoop:
    def __init__(self, cfg: TrainConfig, algorithm: Algorithm, session, run_dir: Path, chunk_queue: int = 256,
                 resume: bool = False, no_actors_s: float | None = NO_ACTORS_S):
        """``no_actors_s``: end the run when actors were seen and none has been alive for this long
        (None: wait for them forever)."""
        self.cfg, self.algorithm, self.run_dir = cfg, algorithm, Path(run_dir)
        self.keys = keys_for(cfg.run_id)
        info = env_info(cfg.env_id)
        self.reward_threshold = info.reward_threshold
        self.limits = ChunkLimits.for_run(cfg.run_id, info.obs_dim, info.num_actions, cfg.chunk_steps,
                                          cfg.envs_per_actor, info.obs_low, info.obs_high, info.max_episode_steps)
        self.learner = seeded_learner(cfg, algorithm)
        self.credit = CreditLedger(credit_window(algorithm.chunks_per_update(cfg), cfg.actors, cfg.lead_chunks))

        self.inbox = BoundedInbox(session, self.keys.all_traj, chunk_queue, self.limits.max_bytes,
                                  source=actor_of_key(self.keys.prefix + "/traj/"))
        self.no_actors_s = no_actors_s
        self.ended_because: str | None = None  # why the run ended early, when it did
        self.weights_pub = reliable_publisher(session, self.keys.weights)
        self.progress_pub = reliable_publisher(session, self.keys.progress)
        self.control_pub = reliable_publisher(session, self.keys.control)
        self.metrics_pub = metrics_publisher(session, self.keys.metrics("learner", "0"))
        self.alive_token = session.liveliness().declare_token(self.keys.alive("learner", "0"))
        self.actors_alive: set[str] = set()  # from the actors' liveliness tokens
        self.actors_ever_alive = False
        self.alone_since: float | None = None  # when the last live actor went
        self.alive_sub = session.liveliness().declare_subscriber(self.keys.all_alive("actor"), self._on_liveliness,
                                                                 history=True)
        self.last_chunk_at: dict[int, float] = {}
        self.visited = VisitedStates(cfg.visited_sample, info.obs_dim, seed=cfg.seed)
        checkpoint = load_checkpoint(self.run_dir / CHECKPOINT) if resume else None
        self.log = MetricsLog(self.run_dir / "metrics.csv", self.learner.metric_names,
                              keep_until_env_steps=checkpoint["counters"]["env_steps"] if checkpoint else None)

        self.start = time.monotonic()
        self.version = 0
        self.env_steps = 0
        self.updates = 0
        self.episodes = 0
        self.dropped_chunks = 0
        self.rejected: Counter[str] = Counter()
        self.recent_returns: deque[float] = deque(maxlen=SOLVE_WINDOW)
        self.chunks_by_actor: Counter[int] = Counter()
        self.version_by_actor: dict[int, int] = {}  # the newest policy version each actor acted with
        self.lags: deque[float] = deque(maxlen=100)
        self.solved_wall_s: float | None = None
        self.solved_env_steps: int | None = None
        self.last_update_metrics: dict[str, float] = {}
        self.last_eval: float | None = None  # the latest --eval-every evaluation's mean return
        self._encoded_weights = b""
        self._last_heartbeat = 0.0
        self._last_checkpoint = time.monotonic()
        self._last_metrics = 0.0
        self._last_chunk = time.monotonic()
        if checkpoint:
            self.restore(checkpoint)
        # This session's rate and ETA count from here (a resumed run starts with its old counters)
        self._steps_at_start, self._session_start = self.env_steps, time.monotonic()
        # Seconds spent handling chunks (decode, validate, observe, update, broadcast) and heartbeating,
        # against this session's wall time: how much of the learner's core the actors keep busy.
        self.busy_s, self._busy_clock_start = 0.0, time.perf_counter()
        self._steps_at_last_line, self._last_progress_line = self.env_steps, time.monotonic()
        self._next_eval = self._eval_due_after(self.env_steps)
        self.broadcast_weights()
        self.publish_progress()

    # --- the loop ---------------------------------------------------------------
    def poll(self, max_wait_s: float = 0.0, max_chunks: int = 64) -> int:
        """Handle up to ``max_chunks`` waiting chunks, and none once the run is done; wait up to
        ``max_wait_s`` for the first. (Going on through the queue after a solve trained on 54k env steps
        and 1.8 s past it before --stop-when-solved stopped.)"""
        deadline = time.monotonic() + max_wait_s
        handled = 0
        while handled < max_chunks and not self.done():
            item = self.inbox.try_recv_from()
            if item is None:
                if handled or time.monotonic() >= deadline:
                    break
                time.sleep(0.0005)
                continue
            with self.busy():
                self.handle(item[1], source=item[0])
            handled += 1
            self._last_chunk = time.monotonic()
        self._periodic()
        return handled

    def poll_until_handled(self, actor_id: int, seq: int, timeout_s: float) -> None:
        """Poll until chunk ``seq`` of ``actor_id`` has been handled (the in-process lockstep)."""
        deadline = time.monotonic() + timeout_s
        while self.credit.received.get(actor_id, -1) < seq and not self.done():  # once done, poll takes no more
            if time.monotonic() > deadline:
                raise TimeoutError(f"chunk {seq} of actor {actor_id} was not handled within {timeout_s:.0f} s "
                                   f"(rejected so far: {self.rejections() or 'none'})")
            self.poll(max_wait_s=0.001, max_chunks=1)

    def handle(self, payload: bytes, source: int | None = None) -> None:
        """Take one chunk; ``source`` is the actor id of the key it came on, which it must claim."""
        try:
            chunk = decode_chunk(payload, self.limits)
        except ProtocolError as exc:
            self.rejected[exc.reason] += 1
            return
        if (reason := self._out_of_turn(chunk, source)) is not None:
            self.rejected[reason] += 1
            return
        self.chunks_by_actor[chunk.actor_id] += 1
        self.last_chunk_at[chunk.actor_id] = time.monotonic()
        self.version_by_actor[chunk.actor_id] = chunk.policy_version
        self.env_steps += chunk.num_steps
        self.lags.append(self.version - chunk.policy_version)
        self.visited.add(chunk.observations[:-1].reshape(-1, self.limits.obs_dim), self.env_steps)
        self._record_episodes(chunk.episode_returns, chunk.episode_lengths)
        if self.learner.observe(chunk, self.version):
            self.dropped_chunks += 1
        self.credit.receive(chunk.actor_id, chunk.seq)
        while self.learner.ready():
            self._update()
        self._release_consumed()

    def _out_of_turn(self, chunk, source: int | None) -> str | None:
        """Why a valid chunk cannot be the next one of its actor in this run (a reason to count), or None."""
        last = self.credit.received.get(chunk.actor_id)
        if source is not None and chunk.actor_id != source:
            return "wrong_key"  # traj/3 carries actor 3's chunks, no one else's
        if chunk.policy_version > self.version:
            return "future_version"
        if last is not None and chunk.seq <= last:
            return "duplicate_seq"
        if last is not None and chunk.seq > last + MAX_SEQ_JUMP:
            return "seq_jump"  # a stranger's seq 2**62 would make every real chunk look like a replay
        return None

    def _update(self) -> None:
        metrics = self.learner.update()
        self.updates += 1
        self.last_update_metrics = metrics
        self.log.write({"kind": "update", "wall_s": self.wall_s, "env_steps": self.env_steps,
                        "updates": self.updates, "weights_version": self.version, **metrics})
        if self.learner.weights_due:
            self.version += 1
            self.broadcast_weights()

    def _every_live_actor_at_its_window(self) -> bool:
        """Whether no chunk can come until the learner consumes: every live actor has a full credit
        window here, unconsumed. A batch takes a share from each of ``--actors`` actors, so with fewer of
        them alive (one restarting, or not all started) it cannot fill, and waiting STALL_S for each
        update cut a 1-of-4 actor-critic to 250 env steps/s."""
        live = [int(a) for a in list(self.actors_alive) if a.isdigit()]
        return bool(live) and all(self.credit.at_window(a) for a in live)

    def _release_consumed(self) -> None:
        if self.credit.release(self.learner.holding):
            self.publish_progress()

    def _record_episodes(self, returns: np.ndarray, lengths: np.ndarray) -> None:
        for ret, length in zip(returns.tolist(), lengths.tolist()):
            self.episodes += 1
            self.recent_returns.append(ret)
            self.log.write({"kind": "episode", "wall_s": self.wall_s, "env_steps": self.env_steps,
                            "updates": self.updates, "weights_version": self.version,
                            "episode_return": ret, "episode_length": length})
        if (self.solved_wall_s is None and self.reward_threshold is not None
                and len(self.recent_returns) == SOLVE_WINDOW
                and np.mean(self.recent_returns) >= self.reward_threshold):
            self.solved_wall_s, self.solved_env_steps = self.wall_s, self.env_steps

    # --- outgoing ---------------------------------------------------------------
    def broadcast_weights(self) -> None:
        arrays = {k: v.detach().cpu().numpy() for k, v in self.learner.policy.state_dict().items()}
        self._encoded_weights = encode_weights(Weights(self.cfg.run_id, self.version, self.env_steps, arrays))
        self.weights_pub.put(self._encoded_weights)

    def publish_progress(self) -> None:
        self.progress_pub.put(encode_progress(Progress(self.cfg.run_id, self.version, self.env_steps,
                                                       dict(self.credit.consumed), dict(self.credit.received))))

    def _periodic(self) -> None:
        now = time.monotonic()
        if (now - self._last_chunk > STALL_S or self._every_live_actor_at_its_window()) \
                and self.learner.ready(stalled=True):
            with self.busy():
                self._update()
                self._release_consumed()
        if self.cfg.checkpoint_every and now - self._last_checkpoint >= self.cfg.checkpoint_every:
            self.save_checkpoint()
        if now - self._last_heartbeat >= HEARTBEAT_S:
            with self.busy():
                self.weights_pub.put(self._encoded_weights)
                self.publish_progress()
            self._last_heartbeat = now
        if now - self._last_metrics >= 1.0:
            self.metrics_pub.put(encode_metrics(Metrics(self.cfg.run_id, "learner", "0", socket.gethostname(),
                                                        os.getpid(), time.time(), self.live_values())))
            self._last_metrics = now
        if self.cfg.eval_every and self.env_steps >= self._next_eval:
            self.evaluate_now()
        if self.cfg.progress_every and now - self._last_progress_line >= self.cfg.progress_every:
            self.print_progress(now)

    def _eval_due_after(self, env_steps: int) -> int:
        every = self.cfg.eval_every
        return (env_steps // every + 1) * every if every else 0

    def evaluate_now(self) -> None:
        """A greedy evaluation during training (--eval-every), logged as a kind=eval row of metrics.csv.
        The same evaluation episodes every time, so the curve compares policies, not luck."""
        returns = evaluate_greedy(self.learner.policy, self.cfg.env_id, self.cfg.eval_every_episodes, self.cfg.seed)
        self.last_eval = float(returns.mean())
        self.log.write({"kind": "eval", "wall_s": self.wall_s, "env_steps": self.env_steps, "updates": self.updates,
                        "weights_version": self.version, "eval_mean": self.last_eval,
                        "eval_std": float(returns.std())})
        self._next_eval = self._eval_due_after(self.env_steps)

    def live_values(self) -> dict[str, float]:
        values = {"env_steps": self.env_steps, "updates": self.updates, "episodes": self.episodes,
                  "actors_alive": len(self.actors_alive), "actors_silent": len(self.silent_actors()),
                  "weights_version": self.version, "dropped_chunks": self.dropped_chunks,
                  "rejected": sum(self.rejections().values()), "queue_dropped": self.inbox.dropped_oldest,
                  "wall_s": self.wall_s,
                  "steps_per_s": self.env_steps / max(self.wall_s, 1e-9)}
        if self.recent_returns:
            values["recent_return"] = float(np.mean(self.recent_returns))
        if self.lags:
            values["policy_lag"] = float(np.mean(self.lags))
        values["skipped_updates"] = self.skipped_updates
        values.update({f"rejected_{reason}": n for reason, n in self.rejections().items()})
        values.update(self.last_update_metrics)
        # A metrics message carries finite numbers only (watchers refuse the rest): an update whose every
        # gradient step was skipped reports no loss rather than NaN.
        return {k: v for k, v in values.items() if np.isfinite(v)}

    @property
    def skipped_updates(self) -> int:
        """Gradient steps skipped because their loss or gradient was not finite (see clip_and_step)."""
        return self.learner.skipped_updates

    def print_progress(self, now: float) -> None:
        rate = (self.env_steps - self._steps_at_last_line) / max(now - self._last_progress_line, 1e-9)
        self._steps_at_last_line, self._last_progress_line = self.env_steps, now
        recent = f"{np.mean(self.recent_returns):7.1f}" if self.recent_returns else "    n/a"
        m = self.last_update_metrics
        fields = [f"[{self.cfg.algo}] {self.env_steps:>9,d} / {self.cfg.steps:,} steps "
                  f"{100 * self.env_steps / self.cfg.steps:5.1f}%", f"ETA {self.eta(now)}", f"{rate:>8,.0f} steps/s",
                  f"return(100) {recent}"]
        if self.last_eval is not None:
            fields.append(f"greedy {self.last_eval:.1f}")
        fields += [f"{name} {m[name]:.3f}" for name in self.algorithm.headline_metrics if name in m]
        lag = f"{np.mean(self.lags):.2f}" if self.lags else "n/a"
        fields += [f"weights v{self.version}", f"lag {lag}", f"actors {len(self.actors_alive)}"]
        line = " | ".join(fields)
        if silent := self.silent_actors():
            line += f" ({len(silent)} silent: {', '.join(silent)})"
        # ZENRL_TTY: a supervisor that passes this process's output on to a terminal
        if sys.stdout.isatty() or os.environ.get("ZENRL_TTY"):
            print("\r" + line, end="", flush=True)
        else:
            print(line, flush=True)

    def eta(self, now: float) -> str:
        """Time left to the budget at this session's mean rate (a solve may end the run sooner)."""
        done = self.env_steps - self._steps_at_start
        if done <= 0:
            return "  --:--"
        left_s = (self.cfg.steps - self.env_steps) / (done / max(now - self._session_start, 1e-9))
        minutes, seconds = divmod(int(max(left_s, 0)), 60)
        return f"{minutes // 60}:{minutes % 60:02d}:{seconds:02d}" if minutes >= 60 else f"{minutes:3d}:{seconds:02d}"

    def _on_liveliness(self, sample) -> None:
        actor = str(sample.key_expr).rsplit("/", 1)[-1]
        if sample.kind == zenoh.SampleKind.PUT:
            self.actors_alive.add(actor)
            self.actors_ever_alive = True
        else:
            self.actors_alive.discard(actor)

    def abandoned(self) -> bool:
        """Whether the actors are gone for good: they were there, and none has been alive for
        ``no_actors_s`` (a Stop that was not ours ends every actor with exit 0, which no supervisor
        restarts). A learner still waiting for its first actor waits on."""
        if self.no_actors_s is None or not self.actors_ever_alive or self.actors_alive:
            self.alone_since = None
            return False
        now = time.monotonic()
        self.alone_since = self.alone_since or now
        if now - self.alone_since < self.no_actors_s:
            return False
        if self.ended_because is None:
            self.ended_because = f"no live actors for {self.no_actors_s:g} s"
            print(f"\nzenrl learner: no live actors for {self.no_actors_s:g} s and none came back; ending the "
                  f"run at {self.env_steps:,} env steps (actors that exit are restarted only by a supervisor; "
                  "a Stop from anyone else ends them too)", file=sys.stderr, flush=True)
        return True

    def silent_actors(self, after_s: float = SILENT_S) -> list[str]:
        """Alive actors that have not delivered a chunk for ``after_s`` seconds."""
        now = time.monotonic()
        return sorted(a for a in list(self.actors_alive)
                      if not a.isdigit() or now - self.last_chunk_at.get(int(a), self.start) > after_s)

    def rejections(self) -> dict[str, int]:
        """Messages refused, by reason: the decoder's and the loop's, and payloads too large to queue."""
        counts = Counter(self.rejected)
        counts["too_large"] += self.inbox.too_large
        counts["bad_key"] += self.inbox.bad_key
        return {reason: n for reason, n in sorted(counts.items()) if n}

    # --- the end ----------------------------------------------------------------
    @property
    def wall_s(self) -> float:
        return time.monotonic() - self.start

    @contextmanager
    def busy(self):
        """Counts the seconds of its block as busy (``busy_s``)."""
        started = time.perf_counter()
        try:
            yield
        finally:
            self.busy_s += time.perf_counter() - started

    @property
    def busy_fraction(self) -> float:
        """This session's busy seconds (see ``busy_s``) over its wall seconds."""
        return min(1.0, self.busy_s / max(time.perf_counter() - self._busy_clock_start, 1e-9))

    def done(self) -> bool:
        return (self.env_steps >= self.cfg.steps or (self.cfg.stop_when_solved and self.solved_wall_s is not None)
                or self.abandoned())

    def stop_actors(self, reason: str = "done") -> None:
        self.control_pub.put(encode_stop(Stop(self.cfg.run_id, reason)))

    # --- checkpoints ----------------------------------------------------------------
    COUNTERS = ("env_steps", "updates", "episodes", "version", "dropped_chunks", "solved_wall_s", "solved_env_steps")

    def checkpoint_state(self) -> dict:
        """Everything a resumed learner needs, as tensors, numbers and strings (weights_only loads it)."""
        return {"algo": self.cfg.algo, "config": self.cfg.to_dict(), "policy": self.learner.policy.state_dict(),
                "learner": self.learner.state_dict(), "wall_s": self.wall_s,
                "counters": {name: getattr(self, name) for name in self.COUNTERS},
                "recent_returns": list(self.recent_returns), "torch_rng": torch.get_rng_state()}

    def save_checkpoint(self) -> None:
        self.log.flush()  # metrics.csv must hold every row up to the checkpoint: a resume keeps exactly those
        save_checkpoint(self.run_dir / CHECKPOINT, self.checkpoint_state())
        self.visited.save(self.run_dir / VISITED)
        self._last_checkpoint = time.monotonic()

    def restore(self, checkpoint: dict) -> None:
        if checkpoint["algo"] != self.cfg.algo:
            raise ValueError(f"the checkpoint is of {checkpoint['algo']}, not {self.cfg.algo}")
        self.learner.load_state_dict(checkpoint["learner"])
        for name, value in checkpoint["counters"].items():
            setattr(self, name, value)
        self.recent_returns.extend(checkpoint["recent_returns"])
        torch.set_rng_state(checkpoint["torch_rng"])
        if (self.run_dir / VISITED).exists():
            self.visited.restore(load_visited(self.run_dir / VISITED))
        self.start = time.monotonic() - checkpoint["wall_s"]  # wall time continues too

    def finish(self, mode: str, actors: int, stopped_by: str | None = None) -> dict:
        self.stop_actors()
        wall_s, busy_fraction = self.wall_s, self.busy_fraction
        if self.cfg.progress_every and sys.stdout.isatty():
            print()
        self.log.close()
        self.save_checkpoint()
        if self.cfg.progress_every and self.cfg.eval_episodes:
            print(f"zenrl: evaluating the greedy policy over {self.cfg.eval_episodes} episodes ...", flush=True)
        returns = evaluate_greedy(self.learner.policy, self.cfg.env_id, self.cfg.eval_episodes, self.cfg.seed)
        summary = {
            "algo": self.cfg.algo, "env_id": self.cfg.env_id, "seed": self.cfg.seed, "mode": mode, "actors": actors,
            "run_id": self.cfg.run_id, "run_dir": str(self.run_dir), "env_steps": self.env_steps, "updates": self.updates, "episodes": self.episodes,
            "weights_version": self.version, "wall_s": round(wall_s, 3),
            "env_steps_per_s": round(self.env_steps / max(wall_s, 1e-9), 1),
            "stopped_by": stopped_by or self.ended_because,
            "solved": self.solved_wall_s is not None,
            "solved_wall_s": None if self.solved_wall_s is None else round(self.solved_wall_s, 3),
            "solved_env_steps": self.solved_env_steps,
            "final_train_return": float(np.mean(self.recent_returns)) if self.recent_returns else None,
            "eval_mean": float(returns.mean()) if len(returns) else None,
            "eval_std": float(returns.std()) if len(returns) else None,
            "eval_episodes": int(len(returns)),
            "dropped_chunks": self.dropped_chunks,
            "rejected": self.rejections(),
            "queue_dropped": self.inbox.dropped_oldest,
            "skipped_updates": self.skipped_updates,
            "peak_rss_mb": peak_rss_mb(),
            "mean_policy_lag": float(np.mean(self.lags)) if self.lags else 0.0,
            "learner_busy_fraction": round(busy_fraction, 4),
            "chunks_received": sum(self.chunks_by_actor.values()),  # this session's, as actors_seen
            "actors_seen": {str(a): {"chunks": n, "last_policy_version": self.version_by_actor[a]}
                            for a, n in sorted(self.chunks_by_actor.items())},
        }
        write_json(self.run_dir / "summary.json", summary)
        return summary
