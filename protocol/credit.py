"""Credit: how many chunks an actor may have in flight, counted alike by the actor and the learner.

An actor publishes chunk ``seq`` only while fewer than ``window`` of its chunks are unconsumed; the
learner's Progress says, per actor, the newest chunk received and the newest one consumed (used up
by an update). Both sides keep the count with the classes here::

    ledger = CreditLedger(window)            # the learner
    ledger.receive(actor, seq)               # a chunk admitted
    if ledger.release(updater.holding):      # chunks the algorithm no longer holds count as consumed
        publish(Progress(consumed=ledger.consumed, received=ledger.received))

    credit = ActorCredit(window)             # an actor
    while credit.has_room():
        publish(chunk(credit.seq)); credit.sent()
    credit.take_consumed(progress.consumed[actor])
"""
from __future__ import annotations

from collections import deque


def credit_window(chunks_per_update: int, num_actors: int, lead_chunks: int) -> int:
    """Chunks an actor may have published beyond what the learner has consumed: its share of one
    update (``chunks_per_update`` over all actors), plus ``lead_chunks`` (-1: another share) to overlap
    acting with learning.

    One share ahead is the most that costs no data: an actor two shares ahead acts chunks that arrive
    two versions old, past PPO's default --max-policy-lag 1."""
    share = -(-chunks_per_update // num_actors)
    return share + (share if lead_chunks == -1 else lead_chunks)


class ActorCredit:
    """An actor's side: the seq of its next chunk, the newest one the learner consumed, and the chunks
    that went down with a broken connection (below ``lost_before``), which stop counting against it."""

    def __init__(self, window: int):
        self.window = window
        self.seq = 0  # the next chunk's
        self.consumed = -1
        self.lost = 0
        self.lost_before = 0

    @property
    def outstanding(self) -> int:
        """Chunks published that the learner has not yet consumed, and still may."""
        lost = self.lost if self.consumed < self.lost_before else 0
        return self.seq - 1 - self.consumed - lost

    def has_room(self) -> bool:
        return self.outstanding < self.window

    def sent(self) -> None:
        self.seq += 1

    def take_consumed(self, consumed: int) -> None:
        self.consumed = max(self.consumed, consumed)

    def resync(self, received: int) -> bool:
        """Take what the learner has received of ours after a (re)connection: chunks after both what
        arrived and what was consumed will never be consumed, so they are lost. An actor that has
        published nothing numbers on after an earlier actor with its id; returns whether it did."""
        numbered_on = self.seq == 0 and received >= 0
        if numbered_on:
            self.seq = received + 1
        self.lost, self.lost_before = max(0, self.seq - 1 - max(received, self.consumed)), self.seq
        return numbered_on


class CreditLedger:
    """The learner's side: per actor, the newest chunk received and the newest consumed. A chunk counts
    as consumed once the algorithm no longer holds it (``Updater.holding``), oldest first."""

    def __init__(self, window: int):
        self.window = window
        self.received: dict[int, int] = {}
        self.consumed: dict[int, int] = {}
        self._receipts: deque[tuple[int, int]] = deque()  # (actor, seq) received, oldest first

    def receive(self, actor: int, seq: int) -> None:
        self.received[actor] = seq
        self._receipts.append((actor, seq))

    def release(self, holding: int) -> bool:
        """Count every chunk beyond the newest ``holding`` as consumed; returns whether any was."""
        changed = False
        while len(self._receipts) > holding:
            actor, seq = self._receipts.popleft()
            self.consumed[actor] = max(self.consumed.get(actor, -1), seq)
            changed = True
        return changed

    def at_window(self, actor: int) -> bool:
        """Whether ``actor`` has its whole window here unconsumed, so it can send nothing more."""
        return actor in self.received and self.received[actor] - self.consumed.get(actor, -1) >= self.window
