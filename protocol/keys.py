"""zenrl's Zenoh key space, in one place (docs/architecture.md shows the same table).

    zenrl/<run_id>/traj/<actor_id>          actor -> learner   TrajectoryChunk
    zenrl/<run_id>/weights                  learner -> actors  Weights
    zenrl/<run_id>/progress                 learner -> actors  Progress (backpressure)
    zenrl/<run_id>/config                   learner -> actors  RunConfig
    zenrl/<run_id>/control                  learner -> actors  Stop
    zenrl/<run_id>/metrics/<role>/<id>      every role -> watchers  Metrics
    zenrl/<run_id>/alive/<role>/<id>        every role's liveliness token (present while it runs)
"""
from __future__ import annotations

import re
from typing import NamedTuple

from .codec import MAX_ACTORS

_RUN_ID = re.compile(r"[A-Za-z0-9_.-]{1,64}")


def check_run_id(run_id: str) -> str:
    """Run ids become key-expression chunks, so Zenoh's special characters are refused."""
    # fullmatch: with match, "$" also matches before a trailing newline, which would let "run\n" through
    if not isinstance(run_id, str) or not _RUN_ID.fullmatch(run_id):
        raise ValueError(f"--run-id {run_id!r}: use 1-64 letters, digits, '_', '-' or '.'")
    return run_id


def actor_id_of(name: str) -> int | None:
    """The actor id a key's last chunk names (``traj/<id>``, ``alive/actor/<id>``): a number below
    MAX_ACTORS written plainly, as actors write theirs; None for anything else, which no actor sent."""
    if not (name.isascii() and name.isdigit() and len(name) <= 4):
        return None
    actor = int(name)
    return actor if actor < MAX_ACTORS and str(actor) == name else None


class RunKeys(NamedTuple):
    run_id: str

    @property
    def prefix(self) -> str:
        return f"zenrl/{self.run_id}"

    def traj(self, actor_id: int) -> str:
        return f"{self.prefix}/traj/{actor_id}"

    @property
    def all_traj(self) -> str:
        return f"{self.prefix}/traj/*"

    @property
    def weights(self) -> str:
        return f"{self.prefix}/weights"

    @property
    def progress(self) -> str:
        return f"{self.prefix}/progress"

    @property
    def config(self) -> str:
        return f"{self.prefix}/config"

    @property
    def control(self) -> str:
        return f"{self.prefix}/control"

    def metrics(self, role: str, source_id: str) -> str:
        return f"{self.prefix}/metrics/{role}/{source_id}"

    @property
    def all_metrics(self) -> str:
        return f"{self.prefix}/metrics/**"


    def alive(self, role: str, source_id: str) -> str:
        return f"{self.prefix}/alive/{role}/{source_id}"

    def all_alive(self, role: str = "*") -> str:
        return f"{self.prefix}/alive/{role}/*"


def keys_for(run_id: str) -> RunKeys:
    return RunKeys(check_run_id(run_id))
