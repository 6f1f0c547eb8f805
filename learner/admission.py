"""Which chunks the learner takes: decoded within the run's limits, and each the next one of its actor.
Every chunk refused is counted by reason."""
from __future__ import annotations

from collections import Counter
from collections.abc import Callable

from zenrl.algos import TrainConfig
from zenrl.protocol import ChunkLimits, ProtocolError, TrajectoryChunk, decode_chunk
from zenrl.protocol.credit import CreditLedger
from zenrl.protocol.keys import actor_id_of
from zenrl.protocol.session import BoundedInbox

# An actor's chunks arrive in order, with gaps only where some were lost or dropped, which is at most its
# credit window (tens of chunks). A larger jump ahead of what the learner has of it is refused.
MAX_SEQ_JUMP = 4096


def actor_of_key(prefix: str) -> Callable[[str], int | None]:
    """The actor id a trajectory key names (``<prefix>/traj/<id>``), or None for a key no actor publishes on."""
    def source(key: str) -> int | None:
        return actor_id_of(key.rsplit("/", 1)[-1]) if key.startswith(prefix) else None
    return source


def chunk_limits(cfg: TrainConfig, info) -> ChunkLimits:
    """What a chunk of ``cfg``'s run may hold, for its env (``info``, an ``env_info``)."""
    return ChunkLimits.for_run(cfg.run_id, info.obs_dim, info.num_actions, cfg.chunk_steps, cfg.envs_per_actor,
                               info.obs_low, info.obs_high, info.max_episode_steps)


class Admission:
    """The gate between the inbox and the learner: a payload becomes a chunk only if it decodes within
    ``limits`` and is the next chunk of the actor whose key it came on (the newest seq of each actor is
    the ``credit`` ledger's)::

        admission = Admission(limits, credit, inbox)
        while (item := inbox.try_recv_from()) is not None:
            if (chunk := admission.admit(item[1], source=item[0], version=stats.version)) is not None:
                credit.receive(chunk.actor_id, chunk.seq)   # ... once the learner has it
        admission.rejections()                              # {"duplicate_seq": 2, "too_large": 1}
    """

    def __init__(self, limits: ChunkLimits, credit: CreditLedger, inbox: BoundedInbox):
        self.limits, self.credit, self.inbox = limits, credit, inbox
        self.rejected: Counter[str] = Counter()  # the decoder's reasons and out_of_turn's

    def admit(self, payload: bytes, source: int | None, version: int) -> TrajectoryChunk | None:
        """The chunk in ``payload``, or None (counted) if it is refused. ``source`` is the actor id of the
        key it came on, which it must claim; ``version`` is the learner's newest weights version."""
        try:
            chunk = decode_chunk(payload, self.limits)
        except ProtocolError as exc:
            self.rejected[exc.reason] += 1
            return None
        if (reason := self.out_of_turn(chunk, source, version)) is not None:
            self.rejected[reason] += 1
            return None
        return chunk

    def out_of_turn(self, chunk: TrajectoryChunk, source: int | None, version: int) -> str | None:
        """Why a valid chunk cannot be the next one of its actor in this run (a reason to count), or None."""
        last = self.credit.received.get(chunk.actor_id)
        if source is not None and chunk.actor_id != source:
            return "wrong_key"  # traj/3 carries actor 3's chunks, no one else's
        if chunk.policy_version > version:
            return "future_version"
        if last is not None and chunk.seq <= last:
            return "duplicate_seq"
        if last is not None and chunk.seq > last + MAX_SEQ_JUMP:
            return "seq_jump"  # a stranger's seq 2**62 would make every real chunk look like a replay
        return None

    def rejections(self) -> dict[str, int]:
        """Messages refused, by reason: the decoder's and the admission's, and payloads too large to queue
        or on a key no actor publishes on (the inbox's counts)."""
        counts = Counter(self.rejected)
        counts["too_large"] += self.inbox.too_large
        counts["bad_key"] += self.inbox.bad_key
        return {reason: n for reason, n in sorted(counts.items()) if n}
