"""The learner's roster of actors: who is alive (their liveliness tokens), who has gone silent, and
whether they are gone for good."""
from __future__ import annotations

import sys

import zenoh

from zenrl.protocol import RunKeys
from zenrl.protocol.keys import actor_id_of

from .stats import RunStats

SILENT_S = 5.0  # an alive actor that sent nothing for this long is reported as silent
# Once actors have been seen, none alive for this long ends the run: a supervisor restarts a dead actor
# within seconds (its backoff is at most 8 s, plus the actor's start-up), so this long means none will come.
NO_ACTORS_S = 60.0


class Roster:
    """The actors as the learner sees them, kept by a liveliness subscriber (on a Zenoh thread) and by
    the chunks they deliver; ``stats`` gives the run's start, env steps and clock (the learner loop's, in
    whose seconds silence and absence count)::

        roster = Roster(session, keys, stats, no_actors_s)
        roster.heard_from(chunk.actor_id)   # an admitted chunk
        roster.silent_actors()              # alive, but no chunk for SILENT_S
        if roster.abandoned():              # no actor alive for no_actors_s: the run ends,
            stopped_by = roster.ended_because   # and says why
    """

    def __init__(self, session: zenoh.Session, keys: RunKeys, stats: RunStats, no_actors_s: float | None):
        """``no_actors_s``: the run is abandoned when actors were seen and none has been alive for this
        long (None: wait for them forever)."""
        self.stats, self.no_actors_s, self.clock = stats, no_actors_s, stats.clock
        self.ended_because: str | None = None  # why the run ended early, when it did
        self.actors_alive: set[str] = set()  # from the actors' liveliness tokens: ids below MAX_ACTORS
        self.bad_tokens = 0  # liveliness tokens under a name that is no actor id
        self.actors_ever_alive = False
        self.joins = 0  # actor tokens that appeared (a new actor, a restarted one, one reconnected)
        self.alone_since: float | None = None  # when the last live actor went
        self.last_chunk_at: dict[int, float] = {}
        self.alive_sub = session.liveliness().declare_subscriber(keys.all_alive("actor"), self._on_liveliness,
                                                                 history=True)

    def _on_liveliness(self, sample) -> None:
        actor = str(sample.key_expr).rsplit("/", 1)[-1]
        if actor_id_of(actor) is None:  # no actor's token: its name would reach the terminal, its count the end rule
            self.bad_tokens += 1
            return
        if sample.kind == zenoh.SampleKind.PUT:
            self.actors_alive.add(actor)
            self.actors_ever_alive = True
            self.joins += 1
        else:
            self.actors_alive.discard(actor)

    def heard_from(self, actor: int) -> None:
        """A chunk of ``actor``'s was admitted now."""
        self.last_chunk_at[actor] = self.clock()

    def live_ids(self) -> list[int]:
        """The ids of the actors alive now."""
        return [int(a) for a in list(self.actors_alive)]

    def silent_actors(self, after_s: float = SILENT_S) -> list[str]:
        """Alive actors that have not delivered a chunk for ``after_s`` seconds."""
        now = self.clock()
        return sorted((a for a in list(self.actors_alive)
                       if now - self.last_chunk_at.get(int(a), self.stats.start) > after_s), key=int)

    def abandoned(self) -> bool:
        """Whether the actors are gone for good: they were there, and none has been alive for
        ``no_actors_s`` (a Stop that was not ours ends every actor with exit 0, which no supervisor
        restarts). A learner still waiting for its first actor waits on."""
        if self.no_actors_s is None or not self.actors_ever_alive or self.actors_alive:
            self.alone_since = None
            return False
        now = self.clock()
        self.alone_since = self.alone_since or now
        if now - self.alone_since < self.no_actors_s:
            return False
        if self.ended_because is None:
            self.ended_because = f"no live actors for {self.no_actors_s:g} s"
            print(f"\nzenrl learner: no live actors for {self.no_actors_s:g} s and none came back; ending the "
                  f"run at {self.stats.env_steps:,} env steps (actors that exit are restarted only by a supervisor; "
                  "a Stop from anyone else ends them too)", file=sys.stderr, flush=True)
        return True
