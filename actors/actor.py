"""An actor: steps a batch of environments with the newest policy and publishes trajectory chunks.

    actor = Actor(cfg, algorithm, session, actor_id=0, num_actors=1)
    actor.wait_for_weights()
    while not actor.stopped:
        if actor.has_credit():         # explicit backpressure: stay within the window
            actor.run_chunk()          # adopt newest weights, step T times, publish one chunk
        else:
            actor.wait_for_credit()

An actor acts only with weights the learner published, and only once a Progress has said what the
learner has of its chunks; which of the learner's messages it believes, and why, is the business of
its LearnerLink (link.py). Its chunks are built by a ChunkBuilder (chunks.py).
"""
from __future__ import annotations

import os
import socket
import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict

import numpy as np
import torch

from zenrl.algos import Algorithm, TrainConfig
from zenrl.protocol import Metrics, TrajectoryChunk, encode_chunk, encode_metrics, keys_for, spans
from zenrl.protocol.credit import ActorCredit, credit_window
from zenrl.protocol.session import metrics_publisher, reliable_publisher

from .chunks import ChunkBuilder
from .envs import env_info, make_vector_env
from .link import LearnerLink, LinkCounts

METRICS_EVERY_S = 1.0
RESTART_SEED_STRIDE = 1_000_003  # a restarted actor's seeds: its first chunk's seq times this, on top


def actor_seed(cfg: TrainConfig, actor_id: int) -> int:
    """The first env seed of actor a: its env i gets seed * 100,003 + a * envs_per_actor + i. The actors of
    one run never share a seed, and the runs of nearby seeds stay apart while actors * envs_per_actor
    < 100,003."""
    return cfg.seed * 100_003 + actor_id * cfg.envs_per_actor


class Actor:
    """Acts with the weights its LearnerLink holds, within the credit the learner grants, and publishes
    each chunk its ChunkBuilder builds (the loop is in the module's docstring)."""

    def __init__(self, cfg: TrainConfig, algorithm: Algorithm, session, actor_id: int, num_actors: int):
        self.cfg, self.actor_id, self.num_actors = cfg, actor_id, num_actors
        keys = keys_for(cfg.run_id)
        info = env_info(cfg.env_id, cfg.env_kwargs_dict)
        # The actor's own random stream for sampling actions: in-process actors share one torch, whose
        # global generator every actor and the learner would otherwise reseed in turn.
        self.rng = torch.Generator().manual_seed(actor_seed(cfg, actor_id) + 1)
        policy = algorithm.make_policy(cfg, info.obs_dim, info.num_actions)
        self.env = make_vector_env(cfg.env_id, cfg.envs_per_actor, env_kwargs=cfg.env_kwargs_dict)
        self.obs, _ = self.env.reset(seed=actor_seed(cfg, actor_id))
        self.credit = ActorCredit(credit_window(algorithm.chunks_per_update(cfg), num_actors, cfg.lead_chunks))
        self.builder = ChunkBuilder(cfg.run_id, actor_id, cfg.chunk_steps, cfg.envs_per_actor, info.obs_dim)

        self.chunk_pub = reliable_publisher(session, keys.traj(actor_id))
        self.metrics = ActorMetrics(metrics_publisher(session, keys.metrics("actor", str(actor_id))),
                                    cfg.run_id, actor_id)
        self.link = LearnerLink(session, cfg.run_id, actor_id, policy, self.credit,
                                observations=lambda: self.obs, numbered_on=self._start_afresh)

    @property
    def policy(self):
        return self.link.weights.policy

    @property
    def version(self) -> int:
        return self.link.weights.version

    @property
    def stopped(self) -> bool:
        return self.link.stop.stopped

    @property
    def alive_token(self):
        return self.link.alive_token

    # --- messages from the learner --------------------------------------------
    def poll_learner(self) -> None:
        """Adopt the newest weights, update credit, notice Stop; never blocks."""
        self.link.poll()

    def _start_afresh(self) -> None:
        """A restarted actor (one that numbers on from a predecessor with its id) resets its envs and
        its random stream from seeds of its own, so it does not replay its predecessor's episodes. They
        depend on the chunks the learner had from that id, so a rerun of the same history repeats them."""
        offset = RESTART_SEED_STRIDE * self.credit.seq
        self.obs, _ = self.env.reset(seed=actor_seed(self.cfg, self.actor_id) + offset)
        self.rng.manual_seed(actor_seed(self.cfg, self.actor_id) + offset + 1)
        self.builder.restart_episodes()

    def has_credit(self) -> bool:
        """Whether to act now: weights in hand, credit left, and no Stop waiting to be confirmed."""
        return self.link.lets_act() and self.credit.has_room()

    def wait_for_weights(self, timeout_s: float | None = None) -> bool:
        return self._wait(lambda: self.version >= 0, timeout_s)

    def wait_for_credit(self, timeout_s: float = 0.5, keep_going: Callable[[], bool] = lambda: True) -> bool:
        """Whether credit came within ``timeout_s``; the wait ends early on Stop or once ``keep_going()`` is false."""
        return self._wait(self.has_credit, timeout_s, keep_going)

    def catch_up(self, version: int, consumed: int, timeout_s: float) -> None:
        """Wait until this actor holds weights ``version`` and knows the learner is done with its
        chunks up to ``consumed`` (the in-process lockstep)."""
        if not self._wait(lambda: (self.version >= version and self.credit.consumed >= consumed
                                   and not self.link.progress.needs_resync), timeout_s):
            raise TimeoutError(f"actor {self.actor_id}: weights v{version} and progress {consumed} did not arrive "
                               f"within {timeout_s:.0f} s (holding v{self.version}, progress {self.credit.consumed})")

    def _wait(self, condition, timeout_s: float | None, keep_going: Callable[[], bool] = lambda: True) -> bool:
        with spans.span("waiting for the learner"):
            deadline = None if timeout_s is None else time.monotonic() + timeout_s
            while True:
                self.poll_learner()
                self.metrics.maybe_put(self.version, self.link.counts)  # an actor that waits still reports
                if condition() or self.stopped or not keep_going():
                    return condition()
                if deadline is not None and time.monotonic() > deadline:
                    return False
                time.sleep(0.0005)

    # --- acting -----------------------------------------------------------------
    def global_env_steps(self) -> int:
        """The run's env steps as best this actor knows: the learner's count plus every actor's
        progress since, assuming they all step at our pace."""
        held = self.link.weights
        return held.env_steps + held.steps_since * self.num_actors

    def run_chunk(self) -> TrajectoryChunk:
        self.poll_learner()
        cfg, version = self.cfg, self.version
        self.builder.start(self.obs)
        with spans.span("env stepping and acting"):
            for t in range(cfg.chunk_steps):
                action = self.policy.act(torch.from_numpy(self.obs), self.global_env_steps(), generator=self.rng)
                actions = action.actions.numpy()
                obs, reward, terminated, truncated, info = self.env.step(actions)
                self.builder.record(t, actions, action.logp.numpy(), obs, reward, terminated, truncated, info)
                self.obs = obs
                self.link.weights.acted(cfg.envs_per_actor)
        chunk = self.builder.finish(self.credit.seq, version)
        with spans.span("chunk encode and publish"):
            self.chunk_pub.put(encode_chunk(chunk))  # encoded once; the buffers are reused next chunk
        self.credit.sent()
        self.metrics.chunk_sent(chunk.num_steps, self.builder.ended_returns)
        self.metrics.maybe_put(self.version, self.link.counts)
        return chunk

    def run(self, keep_going: Callable[[], bool] = lambda: True) -> None:
        """The actor process's loop, until the learner says Stop or ``keep_going()`` is false
        (a supervised actor: no stop request from its supervisor, which still exists). A wait for credit
        checks ``keep_going`` at every poll, so the actor leaves within a poll of being told to stop."""
        while not self.stopped and keep_going():
            if self.has_credit():
                self.run_chunk()
            else:
                self.wait_for_credit(keep_going=keep_going)


class ActorMetrics:
    """What an actor reports, put as soon as it starts (so a run shorter than METRICS_EVERY_S still
    shows its actors) and then at most every METRICS_EVERY_S, while it acts and while it waits:

        metrics.chunk_sent(chunk.num_steps, builder.ended_returns)   # each chunk published
        metrics.maybe_put(actor.version, link.counts)                 # after each chunk, and while waiting
    """

    def __init__(self, publisher, run_id: str, actor_id: int):
        self.pub, self.run_id, self.source_id = publisher, run_id, str(actor_id)
        self.steps = 0
        self.episodes = 0
        self.recent_returns: deque[float] = deque(maxlen=100)
        self.last_put = time.monotonic()  # or the start, before the first put
        self.first_put_due = True
        self._steps_at_last_put = 0

    def chunk_sent(self, steps: int, ended_returns: list[float]) -> None:
        self.steps += steps
        self.episodes += len(ended_returns)
        self.recent_returns.extend(ended_returns)

    def maybe_put(self, policy_version: int, counts: LinkCounts) -> None:
        now = time.monotonic()
        if not self.first_put_due and now - self.last_put < METRICS_EVERY_S:
            return
        values = {
            "env_steps": self.steps,
            "steps_per_s": (self.steps - self._steps_at_last_put) / max(now - self.last_put, 1e-9),
            "episodes": self.episodes, "policy_version": policy_version,
            **asdict(counts),  # rejected_weights ... reconnects, in LinkCounts' order
        }
        if self.recent_returns:
            values["recent_return"] = float(np.mean(self.recent_returns))
        self.pub.put(encode_metrics(Metrics(self.run_id, "actor", self.source_id, socket.gethostname(),
                                            os.getpid(), time.time(), values)))
        self.last_put, self._steps_at_last_put, self.first_put_due = now, self.steps, False
