"""An actor: steps a batch of environments with the newest policy and publishes trajectory chunks.

    actor = Actor(cfg, algorithm, session, actor_id=0, num_actors=1)
    actor.wait_for_weights()
    while not actor.stopped:
        if actor.has_credit():         # explicit backpressure: stay within the window
            actor.run_chunk()          # adopt newest weights, step T times, publish one chunk
        else:
            actor.wait_for_credit()

Until the learner's first weights arrive an actor does not act, so every step
in a run is taken by a version the learner published (version 0 is the
learner's initial network). Nor does it act before the learner's first Progress:
a restarted actor continues the chunk numbering its predecessor left off at.
When the connection to the learner breaks and comes back (the learner's
liveliness token goes and returns), whatever was in flight is lost; the next
Progress says what arrived, and the lost chunks stop counting against credit;
the actor also takes the learner's weights whatever their version, because it
may be a restarted learner behind the one that went away.

Anyone who can reach the learner's endpoint can publish on the actors' keys, so
an actor trusts no single message further than it can check it:

* Weights are adopted only when they give finite outputs on a probe batch (the
  observations in hand); otherwise they are refused and counted.
* Versions: newer weights are adopted at once when at most MAX_VERSION_JUMP
  versions ahead; a message that disagrees with the version held (older, or
  implausibly far ahead) is not. When every weights message for WEIGHTS_DISAGREE_S
  (four of the learner's heartbeats) has disagreed, the version held is not the
  one being broadcast (a stranger's, or a restarted learner's predecessor's), and
  the actor takes the newest it received. So one message can never stall an
  actor for good; a stranger who keeps publishing can, and only authentication
  stops that.
* Progress that claims more consumed than received is ignored; so is Progress
  that claims more of our chunks than we have sent, unless every Progress says so
  for PROGRESS_AHEAD_S: then another publisher's chunks under our id did reach the
  learner (which would take ours for replays), and the actor numbers on after them.
* A Stop is obeyed once the learner has gone quiet (no weights or Progress for
  STOP_CONFIRM_S after it): a learner that stops has stopped heartbeating. If the
  heartbeats go on, the Stop was not the learner's, and is ignored and counted.
"""
from __future__ import annotations

import copy
import os
import socket
import time
from collections import deque
from collections.abc import Callable

import numpy as np
import torch
import zenoh

from zenrl.algos import Algorithm, TrainConfig
from zenrl.protocol import (Metrics, ProtocolError, TrajectoryChunk, decode_progress, decode_stop, decode_weights,
                      encode_chunk, encode_metrics, keys_for)
from zenrl.protocol.credit import ActorCredit, credit_window
from zenrl.protocol.session import latest_subscriber, metrics_publisher, pull_subscriber, reliable_publisher

from .envs import env_info, final_observations, make_vector_env

METRICS_EVERY_S = 1.0
# A learner broadcasts a version per update: a few per second for PPO, up to ~30 for DQN. A thousand
# ahead of ours is more than a minute of learning; a slow actor that really is that far behind waits
# WEIGHTS_DISAGREE_S before it takes them.
MAX_VERSION_JUMP = 1000
WEIGHTS_DISAGREE_S = 2.0  # the learner re-sends its weights every 0.5 s (learner.HEARTBEAT_S)
PROGRESS_AHEAD_S = 2.0  # Progress (every 0.5 s) that claims more of our chunks than we sent, for this long
STOP_CONFIRM_S = 1.5  # after a Stop, the learner's silence for this long confirms it
STOP_DENIED_S = 0.75  # a heartbeat this long after a Stop (beyond one in flight with it) denies it


RESTART_SEED_STRIDE = 1_000_003  # a restarted actor's seeds: its first chunk's seq times this, on top


def actor_seed(cfg: TrainConfig, actor_id: int) -> int:
    """The first env seed of actor a: its env i gets seed * 100,003 + a * envs_per_actor + i. The actors of
    one run never share a seed, and the runs of nearby seeds stay apart while actors * envs_per_actor
    < 100,003."""
    return cfg.seed * 100_003 + actor_id * cfg.envs_per_actor


class Actor:
    def __init__(self, cfg: TrainConfig, algorithm: Algorithm, session, actor_id: int, num_actors: int):
        self.cfg, self.actor_id, self.num_actors = cfg, actor_id, num_actors
        self.keys = keys_for(cfg.run_id)
        info = env_info(cfg.env_id)
        self.obs_dim = info.obs_dim
        # The actor's own random stream for sampling actions: in-process actors share one torch, and
        # seeding its global generator here made every actor (and then the learner) reseed the same one.
        self.rng = torch.Generator().manual_seed(actor_seed(cfg, actor_id) + 1)
        self.policy = algorithm.make_policy(cfg, info.obs_dim, info.num_actions)
        self._spare_policy = copy.deepcopy(self.policy)  # new weights are loaded and probed here, then swapped in
        self.expected_shapes = {k: tuple(v.shape) for k, v in self.policy.state_dict().items()}
        self.env = make_vector_env(cfg.env_id, cfg.envs_per_actor)
        self.obs, _ = self.env.reset(seed=actor_seed(cfg, actor_id))
        self.credit = ActorCredit(credit_window(algorithm.chunks_per_update(cfg), num_actors, cfg.lead_chunks))

        self.chunk_pub = reliable_publisher(session, self.keys.traj(actor_id))
        self.metrics_pub = metrics_publisher(session, self.keys.metrics("actor", str(actor_id)))
        self.weights_sub = latest_subscriber(session, self.keys.weights)
        self.progress_sub = latest_subscriber(session, self.keys.progress)
        self.control_sub = pull_subscriber(session, self.keys.control, 8)
        self.alive_token = session.liveliness().declare_token(self.keys.alive("actor", str(actor_id)))
        self._learner_seen, self._rejoins, self._rejoins_seen = False, 0, 0  # before the callback can run
        self.learner_sub = session.liveliness().declare_subscriber(self.keys.alive("learner", "0"),
                                                                   self._on_learner_liveliness, history=True)

        self.version = -1
        self.weights_env_steps = 0
        self.steps_since_weights = 0
        self.needs_resync = True  # until a Progress says what the learner has of ours
        self.reconnects = 0
        self.stopped = False
        self.rejected_weights = 0  # weights that do not fit, are not finite, or give non-finite outputs
        self.ignored_weights = 0  # weights whose version disagreed with ours (see the module's docstring)
        self.ignored_progress = 0  # Progress that does not decode, or claims what cannot be
        self.ignored_stops = 0
        self._disagree_since: float | None = None
        self._ahead_since: float | None = None
        self.renumbered = 0  # times the learner had received more under our id than we sent (see _progress_ahead)
        self._stop_heard_at: float | None = None
        self._last_heard = time.monotonic()  # the last weights or Progress from the learner
        self.steps = 0
        self.episodes = 0
        self.recent_returns: deque[float] = deque(maxlen=100)
        self.running_return = np.zeros(cfg.envs_per_actor, dtype=np.float64)
        self.running_length = np.zeros(cfg.envs_per_actor, dtype=np.int64)
        self._alloc_buffers()
        self._last_metrics = time.monotonic()
        self._steps_at_metrics = 0

    def _alloc_buffers(self) -> None:
        t, n, d = self.cfg.chunk_steps, self.cfg.envs_per_actor, self.obs_dim
        self.buf_obs = np.zeros((t + 1, n, d), dtype=np.float32)
        self.buf_actions = np.zeros((t, n), dtype=np.int64)
        self.buf_rewards = np.zeros((t, n), dtype=np.float32)
        self.buf_terminated = np.zeros((t, n), dtype=bool)
        self.buf_truncated = np.zeros((t, n), dtype=bool)
        self.buf_logp = np.zeros((t, n), dtype=np.float32)

    # --- messages from the learner --------------------------------------------
    def poll_learner(self) -> None:
        """Adopt the newest weights, update credit, notice Stop; never blocks."""
        if self._rejoins != self._rejoins_seen:  # the connection broke and came back
            self._rejoins_seen = self._rejoins
            self.reconnects += 1
            self.needs_resync = True
            self.version = -1  # it may be a restarted learner, a version or more behind ours: take its weights
        while (sample := self.control_sub.try_recv()) is not None:
            try:
                decode_stop(sample.payload.to_bytes(), self.cfg.run_id)
            except ProtocolError:
                continue
            self._stop_heard_at = self._stop_heard_at or time.monotonic()
        if (sample := self.weights_sub.try_recv()) is not None:
            try:
                weights = decode_weights(sample.payload.to_bytes(), self.cfg.run_id, self.expected_shapes)
            except ProtocolError:
                self.rejected_weights += 1
            else:
                self._last_heard = time.monotonic()
                self._consider_weights(weights)
        if (sample := self.progress_sub.try_recv()) is not None:
            try:
                progress = decode_progress(sample.payload.to_bytes(), self.cfg.run_id)
            except ProtocolError:
                self.ignored_progress += 1
            else:
                self._last_heard = time.monotonic()
                self._take_progress(progress)
        self._settle_stop()

    # --- what to believe ----------------------------------------------------------
    def _consider_weights(self, weights) -> None:
        """Adopt plausible newer weights at once, and disagreeing ones only after WEIGHTS_DISAGREE_S."""
        if weights.version == self.version:  # the learner's heartbeat: what we hold is what it broadcasts
            self._disagree_since = None
            return
        if self.version < 0 or self.version < weights.version <= self.version + MAX_VERSION_JUMP:
            self._adopt(weights)
            return
        now = time.monotonic()
        self._disagree_since = self._disagree_since or now
        if now - self._disagree_since >= WEIGHTS_DISAGREE_S:
            self._adopt(weights)  # every message for a while disagreed with our version: it is not the run's
        else:
            self.ignored_weights += 1

    def _adopt(self, weights) -> None:
        """Load ``weights`` into the spare network; swap it in only if it acts finitely on a probe batch."""
        self._spare_policy.load_state_dict({k: torch.from_numpy(v.copy()) for k, v in weights.arrays.items()})
        if not self._gives_finite_outputs(self._spare_policy):
            self.rejected_weights += 1  # finite weights can still overflow (rows of 3e38): keep our own
            return
        self.policy, self._spare_policy = self._spare_policy, self.policy
        self.version, self.weights_env_steps = weights.version, weights.env_steps
        self.steps_since_weights = 0
        self._disagree_since = None

    def _gives_finite_outputs(self, policy) -> bool:
        """The network's outputs for the observations in hand and for zeros: describe() draws no random
        numbers, so probing leaves a seeded run's sequence of actions as it was."""
        probe = torch.from_numpy(np.concatenate([self.obs, np.zeros((1, self.obs_dim), np.float32)]))
        return all(torch.isfinite(v).all() for v in policy.describe(probe).values() if v.is_floating_point())

    def _take_progress(self, progress) -> None:
        consumed = progress.consumed.get(self.actor_id, -1)
        received = progress.received.get(self.actor_id, -1)
        if consumed > received:  # the learner consumes only what it received
            self.ignored_progress += 1
            return
        if self.credit.seq > 0 and received > self.credit.seq - 1:
            self._progress_ahead(received)
            return
        self._ahead_since = None
        self.credit.take_consumed(consumed)
        if self.needs_resync:
            self._resync(received)

    def _progress_ahead(self, received: int) -> None:
        """A Progress says the learner received more under our id than we sent. One such message is a
        forgery, and ignored. If every Progress says so for PROGRESS_AHEAD_S, someone else's chunks under
        our id did reach the learner, and ours now look like replays to it: number on after them."""
        now = time.monotonic()
        self._ahead_since = self._ahead_since or now
        if now - self._ahead_since < PROGRESS_AHEAD_S:
            self.ignored_progress += 1
            return
        self.renumbered += 1
        self.credit.seq, self._ahead_since = received + 1, None
        self.needs_resync = True  # the next Progress, now consistent with our seq, sets the credit afresh

    def _settle_stop(self) -> None:
        """A Stop stands once the learner has been quiet for STOP_CONFIRM_S after it; heartbeats
        STOP_DENIED_S after it mean the learner goes on, and the Stop was someone else's."""
        if self._stop_heard_at is None:
            return
        now = time.monotonic()
        if self._last_heard > self._stop_heard_at + STOP_DENIED_S:
            self._stop_heard_at = None
            self.ignored_stops += 1
        elif now - max(self._last_heard, self._stop_heard_at) >= STOP_CONFIRM_S:
            self.stopped = True

    def _on_learner_liveliness(self, sample) -> None:  # on a Zenoh thread: only counts
        # Every PUT after the first is the token coming back over a new connection. (A client does
        # not always hear the DELETE when its link to the router dies: measured across a cut veth.)
        if sample.kind == zenoh.SampleKind.PUT:
            self._rejoins += self._learner_seen
            self._learner_seen = True

    def _resync(self, received: int) -> None:
        if self.credit.resync(received):
            self._start_afresh()
        self.needs_resync = False

    def _start_afresh(self) -> None:
        """A restarted actor (one that numbers on from a predecessor with its id) resets its envs and
        its random stream from seeds of its own, so it does not replay its predecessor's episodes. They
        depend on the chunks the learner had from that id, so a rerun of the same history repeats them."""
        offset = RESTART_SEED_STRIDE * self.credit.seq
        self.obs, _ = self.env.reset(seed=actor_seed(self.cfg, self.actor_id) + offset)
        self.rng.manual_seed(actor_seed(self.cfg, self.actor_id) + offset + 1)
        self.running_return[:] = 0.0
        self.running_length[:] = 0

    def has_credit(self) -> bool:
        """Whether to act now: weights in hand, credit left, and no Stop waiting to be confirmed."""
        return (self.version >= 0 and not self.needs_resync and self.credit.has_room()
                and self._stop_heard_at is None)

    def wait_for_weights(self, timeout_s: float | None = None) -> bool:
        return self._wait(lambda: self.version >= 0, timeout_s)

    def wait_for_credit(self, timeout_s: float = 0.5) -> bool:
        return self._wait(self.has_credit, timeout_s)

    def catch_up(self, version: int, consumed: int, timeout_s: float) -> None:
        """Wait until this actor holds weights ``version`` and knows the learner is done with its
        chunks up to ``consumed`` (the in-process lockstep)."""
        if not self._wait(lambda: self.version >= version and self.credit.consumed >= consumed and not self.needs_resync,
                          timeout_s):
            raise TimeoutError(f"actor {self.actor_id}: weights v{version} and progress {consumed} did not arrive "
                               f"within {timeout_s:.0f} s (holding v{self.version}, progress {self.credit.consumed})")

    def _wait(self, condition, timeout_s: float | None) -> bool:
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while True:
            self.poll_learner()
            self._maybe_publish_metrics()  # an actor that waits (for credit, or on a Stop) still reports
            if condition() or self.stopped:
                return condition()
            if deadline is not None and time.monotonic() > deadline:
                return False
            time.sleep(0.0005)

    # --- acting -----------------------------------------------------------------
    def global_env_steps(self) -> int:
        """The run's env steps as best this actor knows: the learner's count plus every actor's
        progress since, assuming they all step at our pace."""
        return self.weights_env_steps + self.steps_since_weights * self.num_actors

    def run_chunk(self) -> TrajectoryChunk:
        self.poll_learner()
        cfg = self.cfg
        version = self.version
        finished_returns, finished_lengths, finals = [], [], []
        episode_steps = self.running_length.copy()
        self.buf_obs[0] = self.obs
        for t in range(cfg.chunk_steps):
            action = self.policy.act(torch.from_numpy(self.obs), self.global_env_steps(), generator=self.rng)
            actions = action.actions.numpy()
            obs, reward, terminated, truncated, info = self.env.step(actions)
            self.buf_actions[t] = actions
            self.buf_logp[t] = action.logp.numpy()
            self.buf_rewards[t] = reward
            self.buf_terminated[t] = terminated
            self.buf_truncated[t] = truncated
            self.running_return += reward
            self.running_length += 1
            done = terminated | truncated
            if done.any():
                finals.append(final_observations(info, truncated, self.obs_dim))
                finished_returns.extend(self.running_return[done].tolist())
                finished_lengths.extend(self.running_length[done].tolist())
                self.running_return[done] = 0.0
                self.running_length[done] = 0
            self.buf_obs[t + 1] = obs
            self.obs = obs
            self.steps_since_weights += cfg.envs_per_actor
        chunk = TrajectoryChunk(
            run_id=cfg.run_id, actor_id=self.actor_id, seq=self.credit.seq, policy_version=version,
            observations=self.buf_obs, actions=self.buf_actions, rewards=self.buf_rewards,
            terminated=self.buf_terminated, truncated=self.buf_truncated,
            final_observations=np.concatenate(finals) if finals else np.zeros((0, self.obs_dim), np.float32),
            behaviour_logp=self.buf_logp,
            episode_returns=np.asarray(finished_returns, dtype=np.float32),
            episode_lengths=np.asarray(finished_lengths, dtype=np.int64), episode_steps=episode_steps,
        )
        self.chunk_pub.put(encode_chunk(chunk))  # encoded once; the buffers are reused next chunk
        self.credit.sent()
        self.steps += chunk.num_steps
        self.episodes += len(finished_returns)
        self.recent_returns.extend(finished_returns)
        self._maybe_publish_metrics()
        return chunk

    def _maybe_publish_metrics(self) -> None:
        now = time.monotonic()
        if now - self._last_metrics < METRICS_EVERY_S:
            return
        values = {
            "env_steps": self.steps, "steps_per_s": (self.steps - self._steps_at_metrics) / (now - self._last_metrics),
            "episodes": self.episodes, "policy_version": self.version,
            "rejected_weights": self.rejected_weights, "ignored_weights": self.ignored_weights,
            "ignored_progress": self.ignored_progress, "ignored_stops": self.ignored_stops,
            "renumbered": self.renumbered,
            "reconnects": self.reconnects,
        }
        if self.recent_returns:
            values["recent_return"] = float(np.mean(self.recent_returns))
        self.metrics_pub.put(encode_metrics(Metrics(self.cfg.run_id, "actor", str(self.actor_id), socket.gethostname(),
                                                    os.getpid(), time.time(), values)))
        self._last_metrics, self._steps_at_metrics = now, self.steps

    def run(self, keep_going: Callable[[], bool] = lambda: True) -> None:
        """The actor process's loop, until the learner says Stop or ``keep_going()`` is false
        (a supervised actor checks that its supervisor still exists)."""
        while not self.stopped and keep_going():
            if self.has_credit():
                self.run_chunk()
            else:
                self.wait_for_credit()
