"""A run's statistics as the learner keeps them: counters, recent returns, policy lags, the solve, and
the seconds the learner is busy; the live values its metrics messages carry and the run's summary."""
from __future__ import annotations

import resource
import time
from collections import Counter, deque
from collections.abc import Callable
from contextlib import contextmanager
from typing import TYPE_CHECKING

import numpy as np

from zenrl.actors.envs import SOLVE_WINDOW

if TYPE_CHECKING:
    from zenrl.actors.evaluate import GreedyEpisodes


def peak_rss_mb() -> float:
    """This process's peak resident memory (Linux reports ru_maxrss in KiB)."""
    return round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)


def evaluation_fields(evaluation: GreedyEpisodes) -> dict:
    """summary.json's fields of a greedy evaluation: its mean, spread, worst return and time-outs."""
    returns = evaluation.returns
    if not len(returns):
        return {"eval_mean": None, "eval_std": None, "eval_worst": None, "eval_timeouts": 0}
    return {"eval_mean": float(returns.mean()), "eval_std": float(returns.std()), "eval_worst": float(returns.min()),
            "eval_timeouts": int(evaluation.timed_out.sum())}


class RunStats:
    """What the learner has taken and done, since the run began (a resumed run restores the counters)::

        stats = RunStats(reward_threshold, clock)          # wall time counts on the loop's clock
        stats.take(chunk)                                  # an admitted chunk
        stats.add_episodes(returns, lengths, log.write)    # its finished episodes, one metrics row each
        stats.updated(metrics); log.write(stats.row("update", metrics))
        summary = stats.summary(run, stopped_by, evaluation, wall_s, busy_fraction, counts)
    """

    def __init__(self, reward_threshold: float | None, clock: Callable[[], float] = time.monotonic):
        self.reward_threshold, self.clock = reward_threshold, clock
        self.start = clock()  # wall time counts from here (a resumed run's, from further back)
        self.version = 0  # of the weights
        self.env_steps = 0
        self.updates = 0
        self.episodes = 0
        self.dropped_chunks = 0  # chunks the algorithm observed and threw away
        self.recent_returns: deque[float] = deque(maxlen=SOLVE_WINDOW)
        self.chunks_by_actor: Counter[int] = Counter()
        self.version_by_actor: dict[int, int] = {}  # the newest policy version each actor acted with
        self.lags: deque[float] = deque(maxlen=100)
        self.solved_wall_s: float | None = None
        self.solved_env_steps: int | None = None
        self.last_update_metrics: dict[str, float] = {}
        self.last_eval: float | None = None  # the latest --eval-every evaluation's mean return

    @property
    def wall_s(self) -> float:
        """The run's seconds on the clock: this session's, and a resumed run's before it."""
        return self.clock() - self.start

    @wall_s.setter
    def wall_s(self, seconds: float) -> None:
        """The run has taken ``seconds`` so far (a resumed run's): wall time continues from there."""
        self.start = self.clock() - seconds

    def row(self, kind: str, values: dict) -> dict:
        """A metrics.csv row of ``kind``: when it was, then ``values``."""
        return {"kind": kind, "wall_s": self.wall_s, "env_steps": self.env_steps, "updates": self.updates,
                "weights_version": self.version, **values}

    def take(self, chunk) -> None:
        """Count an admitted chunk: its actor, its policy version, its steps and how far behind it acted."""
        self.chunks_by_actor[chunk.actor_id] += 1
        self.version_by_actor[chunk.actor_id] = chunk.policy_version
        self.env_steps += chunk.num_steps
        self.lags.append(self.version - chunk.policy_version)

    def add_episodes(self, returns: np.ndarray, lengths: np.ndarray, write: Callable[[dict], None]) -> None:
        """Count finished episodes, each written as a row, and note the solve: the mean return of the
        last SOLVE_WINDOW episodes reaching the env's reward threshold for the first time."""
        for ret, length in zip(returns.tolist(), lengths.tolist()):
            self.episodes += 1
            self.recent_returns.append(ret)
            write(self.row("episode", {"episode_return": ret, "episode_length": length}))
        if (self.solved_wall_s is None and self.reward_threshold is not None
                and len(self.recent_returns) == SOLVE_WINDOW
                and np.mean(self.recent_returns) >= self.reward_threshold):
            self.solved_wall_s, self.solved_env_steps = self.wall_s, self.env_steps

    def updated(self, metrics: dict[str, float]) -> None:
        self.updates += 1
        self.last_update_metrics = metrics

    def live_values(self, actors_alive: int, actors_silent: int, rejections: dict[str, int], queue_dropped: int,
                    skipped_updates: int) -> dict[str, float]:
        """What a metrics message carries, with the counts kept elsewhere (the roster's, the admission's,
        the inbox's and the algorithm's)."""
        values = {"env_steps": self.env_steps, "updates": self.updates, "episodes": self.episodes,
                  "actors_alive": actors_alive, "actors_silent": actors_silent,
                  "weights_version": self.version, "dropped_chunks": self.dropped_chunks,
                  "rejected": sum(rejections.values()), "queue_dropped": queue_dropped,
                  "wall_s": self.wall_s,
                  "steps_per_s": self.env_steps / max(self.wall_s, 1e-9)}
        if self.recent_returns:
            values["recent_return"] = float(np.mean(self.recent_returns))
        if self.lags:
            values["policy_lag"] = float(np.mean(self.lags))
        values["skipped_updates"] = skipped_updates
        values.update({f"rejected_{reason}": n for reason, n in rejections.items()})
        values.update(self.last_update_metrics)
        # A metrics message carries finite numbers only (watchers refuse the rest): an update whose every
        # gradient step was skipped reports no loss rather than NaN.
        return {k: v for k, v in values.items() if np.isfinite(v)}

    def summary(self, run: dict, stopped_by: str | None, evaluation: GreedyEpisodes, wall_s: float,
                busy_fraction: float, counts: dict) -> dict:
        """summary.json: ``run`` (what ran: algo, env, seed, mode, actors, run id and directory), these
        statistics, the final ``evaluation``, and ``counts`` (rejected, queue_dropped and
        skipped_updates, kept elsewhere), with ``wall_s`` and ``busy_fraction`` as the run ended."""
        returns = evaluation.returns
        return {
            **run, "env_steps": self.env_steps, "updates": self.updates, "episodes": self.episodes,
            "weights_version": self.version, "wall_s": round(wall_s, 3),
            "env_steps_per_s": round(self.env_steps / max(wall_s, 1e-9), 1),
            "stopped_by": stopped_by,
            "solved": self.solved_wall_s is not None,
            "solved_wall_s": None if self.solved_wall_s is None else round(self.solved_wall_s, 3),
            "solved_env_steps": self.solved_env_steps,
            "final_train_return": float(np.mean(self.recent_returns)) if self.recent_returns else None,
            **evaluation_fields(evaluation),
            "eval_episodes": int(len(returns)),
            "dropped_chunks": self.dropped_chunks,
            **counts,
            "peak_rss_mb": peak_rss_mb(),
            "mean_policy_lag": float(np.mean(self.lags)) if self.lags else 0.0,
            "learner_busy_fraction": round(busy_fraction, 4),
            "chunks_received": sum(self.chunks_by_actor.values()),  # this session's, as actors_seen
            "actors_seen": {str(a): {"chunks": n, "last_policy_version": self.version_by_actor[a]}
                            for a, n in sorted(self.chunks_by_actor.items())},
        }


class BusyClock:
    """Seconds spent handling chunks (decode, validate, observe, update, broadcast) and heartbeating,
    against this session's wall time: how much of the learner's core the actors keep busy::

        busy = BusyClock()
        with busy():
            loop.handle(payload)
        busy.fraction
    """

    def __init__(self):
        self.busy_s, self._started = 0.0, time.perf_counter()

    @contextmanager
    def __call__(self):
        """Counts the seconds of its block as busy (``busy_s``)."""
        started = time.perf_counter()
        try:
            yield
        finally:
            self.busy_s += time.perf_counter() - started

    @property
    def fraction(self) -> float:
        """This session's busy seconds (see ``busy_s``) over its wall seconds."""
        return min(1.0, self.busy_s / max(time.perf_counter() - self._started, 1e-9))
