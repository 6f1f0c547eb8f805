"""An actor's link to its learner: what it hears of the learner, and what of that it believes.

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
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
import zenoh

from zenrl.protocol import ProtocolError, decode_progress, decode_stop, decode_weights, keys_for, spans
from zenrl.protocol.credit import ActorCredit
from zenrl.protocol.session import latest_subscriber, pull_subscriber

# A learner publishes a version per update, at most a few dozen a second: a thousand ahead of ours is
# more than half a minute of learning, and an actor that really is that far behind takes them after
# WEIGHTS_DISAGREE_S.
MAX_VERSION_JUMP = 1000
WEIGHTS_DISAGREE_S = 2.0  # the learner re-sends its weights every 0.5 s (learner.HEARTBEAT_S)
PROGRESS_AHEAD_S = 2.0  # Progress (every 0.5 s) that claims more of our chunks than we sent, for this long
STOP_CONFIRM_S = 1.5  # after a Stop, the learner's silence for this long confirms it
STOP_DENIED_S = 0.75  # a heartbeat this long after a Stop (beyond one in flight with it) denies it


@dataclass
class LinkCounts:
    """The messages an actor did not believe, and the link's breaks; its metrics report each by name."""
    rejected_weights: int = 0  # weights that do not fit, are not finite, or give non-finite outputs
    ignored_weights: int = 0  # weights whose version disagreed with ours
    ignored_progress: int = 0  # Progress that does not decode, or claims what cannot be
    ignored_stops: int = 0
    renumbered: int = 0  # times the learner had received more under our id than we sent
    reconnects: int = 0


class HeldWeights:
    """The policy an actor acts with, and the rules for taking new weights into it:

        held = HeldWeights(policy, observations=lambda: actor.obs, counts=counts)
        held.consider(decode_weights(payload, run_id, held.shapes))   # each weights message
        action = held.policy.act(obs, env_steps, generator=rng)
        held.acted(num_envs)
    """

    def __init__(self, policy, observations: Callable[[], np.ndarray], counts: LinkCounts):
        self.policy = policy
        self._spare = copy.deepcopy(policy)  # new weights are loaded and probed here, then swapped in
        # Each network's parameters and buffers as writable arrays on their storage: new weights are copied
        # straight into them, where load_state_dict's walk of the modules took about half of an adoption.
        # The two networks keep their tensors for the actor's life (nothing reassigns or moves them).
        self._arrays = {id(net): {k: v.numpy() for k, v in net.state_dict().items()} for net in (policy, self._spare)}
        self.shapes = {k: v.shape for k, v in self._arrays[id(policy)].items()}
        self._observations = observations  # the probe batch: the observations in hand
        self.counts = counts
        self.version = -1
        self.env_steps = 0  # the learner's env steps when it published the weights held
        self.steps_since = 0  # our env steps since we took them
        self._disagree_since: float | None = None

    def acted(self, steps: int) -> None:
        self.steps_since += steps

    def consider(self, weights) -> None:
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
            self.counts.ignored_weights += 1

    def _adopt(self, weights) -> None:
        """Load ``weights`` into the spare network; swap it in only if it acts finitely on a probe batch."""
        spare = self._arrays[id(self._spare)]
        if weights.arrays.keys() != spare.keys():
            raise ValueError(f"weights for {sorted(weights.arrays)}, not for this policy's {sorted(spare)}")
        for name, array in weights.arrays.items():
            if array.shape != spare[name].shape:  # copyto would broadcast
                raise ValueError(f"weights {name} of shape {array.shape}, not {spare[name].shape}")
            np.copyto(spare[name], array)
        if not self._gives_finite_outputs(self._spare):
            self.counts.rejected_weights += 1  # finite weights can still overflow (rows of 3e38): keep our own
            return
        self.policy, self._spare = self._spare, self.policy
        self.version, self.env_steps = weights.version, weights.env_steps
        spans.moment("first weights adopted")
        self.steps_since = 0
        self._disagree_since = None

    def _gives_finite_outputs(self, policy) -> bool:
        """The network's outputs for the observations in hand and for zeros: describe() draws no random
        numbers, so probing leaves a seeded run's actions unchanged."""
        obs = self._observations()
        probe = torch.from_numpy(np.concatenate([obs, np.zeros((1, obs.shape[1]), np.float32)]))
        return all(torch.isfinite(v).all() for v in policy.describe(probe).values() if v.is_floating_point())


class ProgressCheck:
    """What the learner has of this actor's chunks, taken into its credit from Progress that can be true:

        check = ProgressCheck(actor_id, credit, numbered_on=start_afresh, counts=counts)
        check.take(decode_progress(payload, run_id))   # each Progress
        if not check.needs_resync and credit.has_room():
            publish(chunk(credit.seq)); credit.sent()
    """

    def __init__(self, actor_id: int, credit: ActorCredit, numbered_on: Callable[[], None], counts: LinkCounts):
        self.actor_id, self.credit, self.counts = actor_id, credit, counts
        self._numbered_on = numbered_on  # called when this actor numbers on after a predecessor with its id
        self.needs_resync = True  # until a Progress says what the learner has of ours
        self._ahead_since: float | None = None

    def take(self, progress) -> None:
        consumed = progress.consumed.get(self.actor_id, -1)
        received = progress.received.get(self.actor_id, -1)
        if consumed > received:  # the learner consumes only what it received
            self.counts.ignored_progress += 1
            return
        if self.credit.seq > 0 and received > self.credit.seq - 1:
            self._ahead(received)
            return
        self._ahead_since = None
        self.credit.take_consumed(consumed)
        if self.needs_resync:
            if self.credit.resync(received):
                self._numbered_on()
            self.needs_resync = False

    def _ahead(self, received: int) -> None:
        """A Progress says the learner received more under our id than we sent. One such message is a
        forgery, and ignored. If every Progress says so for PROGRESS_AHEAD_S, someone else's chunks under
        our id did reach the learner, and ours now look like replays to it: number on after them."""
        now = time.monotonic()
        self._ahead_since = self._ahead_since or now
        if now - self._ahead_since < PROGRESS_AHEAD_S:
            self.counts.ignored_progress += 1
            return
        self.counts.renumbered += 1
        self.credit.seq, self._ahead_since = received + 1, None
        self.needs_resync = True  # the next Progress, now consistent with our seq, sets the credit afresh


class StopCheck:
    """Whether a Stop is the learner's: it is once the learner goes quiet after it.

        check.heard_stop()         # a Stop decoded
        check.heard_learner()      # weights or Progress decoded
        check.settle()             # each poll: confirms the Stop (stopped), or forgets it
    """

    def __init__(self, counts: LinkCounts):
        self.counts = counts
        self.stopped = False
        self.heard_at: float | None = None  # when the Stop waiting to be settled arrived
        self._last_heard = time.monotonic()  # the last weights or Progress from the learner

    @property
    def pending(self) -> bool:
        return self.heard_at is not None

    def heard_stop(self) -> None:
        self.heard_at = self.heard_at or time.monotonic()

    def heard_learner(self) -> None:
        self._last_heard = time.monotonic()

    def settle(self) -> None:
        """A Stop stands once the learner has been quiet for STOP_CONFIRM_S after it; heartbeats
        STOP_DENIED_S after it mean the learner goes on, and the Stop was someone else's."""
        if self.heard_at is None:
            return
        now = time.monotonic()
        if self._last_heard > self.heard_at + STOP_DENIED_S:
            self.heard_at = None
            self.counts.ignored_stops += 1
        elif now - max(self._last_heard, self.heard_at) >= STOP_CONFIRM_S:
            self.stopped = True


class LearnerLink:
    """An actor's subscriptions to its learner's weights, Progress, Stop and liveliness, its own liveliness
    token, and what it believes of what it hears:

        link = LearnerLink(session, run_id, actor_id, policy, credit, observations, numbered_on)
        while not link.stop.stopped:
            link.poll()                                   # never blocks
            if link.lets_act() and credit.has_room():
                act with link.weights.policy; publish(chunk(credit.seq)); credit.sent()
    """

    def __init__(self, session, run_id: str, actor_id: int, policy, credit: ActorCredit,
                 observations: Callable[[], np.ndarray], numbered_on: Callable[[], None]):
        keys = keys_for(run_id)
        self.run_id = run_id
        self.counts = LinkCounts()
        self.weights = HeldWeights(policy, observations, self.counts)
        self.progress = ProgressCheck(actor_id, credit, numbered_on, self.counts)
        self.stop = StopCheck(self.counts)
        self.weights_sub = latest_subscriber(session, keys.weights)
        self.progress_sub = latest_subscriber(session, keys.progress)
        self.control_sub = pull_subscriber(session, keys.control, 8)
        self.alive_token = session.liveliness().declare_token(keys.alive("actor", str(actor_id)))
        self._learner_seen, self._rejoins, self._rejoins_seen = False, 0, 0  # before the callback can run
        self.learner_sub = session.liveliness().declare_subscriber(keys.alive("learner", "0"),
                                                                   self._on_learner_liveliness, history=True)

    def lets_act(self) -> bool:
        """Weights in hand, credit known, and no Stop waiting to be confirmed."""
        return self.weights.version >= 0 and not self.progress.needs_resync and not self.stop.pending

    def poll(self) -> None:
        """Take the newest weights and Progress, and notice Stop; never blocks."""
        if self._rejoins != self._rejoins_seen:  # the connection broke and came back
            self._rejoins_seen = self._rejoins
            self.counts.reconnects += 1
            self.progress.needs_resync = True
            self.weights.version = -1  # it may be a restarted learner, a version or more behind ours: take its weights
        while (sample := self.control_sub.try_recv()) is not None:
            try:
                decode_stop(sample.payload.to_bytes(), self.run_id)
            except ProtocolError:
                continue
            self.stop.heard_stop()
        if (sample := self.weights_sub.try_recv()) is not None:
            try:
                weights = decode_weights(sample.payload.to_bytes(), self.run_id, self.weights.shapes)
            except ProtocolError:
                self.counts.rejected_weights += 1
            else:
                self.stop.heard_learner()
                self.weights.consider(weights)
        if (sample := self.progress_sub.try_recv()) is not None:
            try:
                progress = decode_progress(sample.payload.to_bytes(), self.run_id)
            except ProtocolError:
                self.counts.ignored_progress += 1
            else:
                self.stop.heard_learner()
                self.progress.take(progress)
        self.stop.settle()

    def _on_learner_liveliness(self, sample) -> None:  # on a Zenoh thread: only counts
        # Every PUT after the first is the token coming back over a new connection: a client does not
        # always hear the DELETE when its link to the router dies.
        if sample.kind == zenoh.SampleKind.PUT:
            self._rejoins += self._learner_seen
            self._learner_seen = True
