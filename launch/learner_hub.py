"""A learner's session: the endpoint it listens on, and its claim to be its run's only learner.

Two runs never share a learner: a learner binds its endpoint before anyone is told it
(``open_learner_hub``), and one that joins a Zenoh network first makes sure no other learner of its
run id is on it (``claim_run_id``).
"""
from __future__ import annotations

import errno
import socket
import sys
import time

import zenoh

from zenrl.protocol import keys_for
from zenrl.protocol.session import open_hub

from .errors import TrainingError

MOVES = 5  # free ports a learner tries when the one it was given is taken


def open_learner_hub(listen: str, connect: str, zenoh_config: str, may_move: bool) -> tuple[zenoh.Session, str]:
    """The learner's session and the endpoint it listens on. Only binding tells whether a port is free
    (another run may have taken it since it was chosen): with ``may_move``, a taken one is left for a
    free loopback port, so no two learners ever share an endpoint."""
    for _ in range(MOVES + 1):
        try:
            return open_hub(listen=[listen] if listen else [], connect=[connect] if connect else [],
                            config_file=zenoh_config or None), listen
        except zenoh.ZError as exc:
            reason = " ".join(str(exc).split()).split(" at /")[0]  # without the Rust source location
            taken = "Address already in use" in reason or f"os error {errno.EADDRINUSE})" in reason
            if not (taken and may_move):
                raise TrainingError(f"--listen {listen}: " + ("in use (another learner, or another program, "
                                    "listens there)" if taken else reason[:300])) from None
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            moved = f"tcp/127.0.0.1:{s.getsockname()[1]}"
        print(f"zenrl learner: {listen} was taken before the learner could listen there; it listens on {moved}",
              file=sys.stderr, flush=True)
        listen = moved
    raise TrainingError(f"no free port to listen on: {MOVES + 1} were taken before the learner could listen")


LINK_WAIT_S = 30.0  # a learner joining a network (--connect) waits this long for the link to check it
CLAIM_SETTLE_S = 0.5  # for a new liveliness token to reach every session of the network (it takes ms)
CLAIM_QUERY_S = 10.0  # for the network's answer to "which learners of this run are alive"


def claim_run_id(session: zenoh.Session, run_id: str, connect: str):
    """Make sure no other learner of ``run_id`` is on the network reached through ``connect``: a second
    one would take the first one's chunks and send its actors other weights. The learner declares a
    token of its own (alive/learner/<its session id>), lets it spread, and then looks for any learner
    token of the run but that one; the token, returned, stays declared while the learner runs. Of two
    learners starting together, the later one (at least) sees the other's and refuses, as tokens spread
    within CLAIM_SETTLE_S: never do both go on. Raises TrainingError if there is another; a network not
    reached within LINK_WAIT_S goes unchecked, with a warning."""
    keys = keys_for(run_id)
    own = keys.alive("learner", str(session.zid()))
    deadline = time.monotonic() + LINK_WAIT_S
    while not (session.info.routers_zid() or session.info.peers_zid()):
        if time.monotonic() >= deadline:
            print(f"zenrl learner: warning: {connect} not reached within {LINK_WAIT_S:g} s, so whether another "
                  f"learner of run {run_id} is there is not checked", file=sys.stderr, flush=True)
            return session.liveliness().declare_token(own)
        time.sleep(0.05)
    token = session.liveliness().declare_token(own)
    time.sleep(CLAIM_SETTLE_S)
    others = [reply for reply in session.liveliness().get(keys.all_alive("learner"), timeout=CLAIM_QUERY_S)
              if reply.ok is not None and str(reply.ok.key_expr) != own]
    if others:
        token.undeclare()
        raise TrainingError(f"run {run_id} has a learner already on the network of {connect} (zenrl watch {run_id} "
                            f"--connect {connect} shows it): give this one another --run-id, or stop that one first")
    return token
