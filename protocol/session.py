"""The one place zenrl opens Zenoh sessions and declares its publishers and subscribers.

Sessions are peers with multicast scouting off and explicit endpoints, so a
run only ever talks to the addresses it was given. A session with neither
``listen`` nor ``connect`` opens no socket at all: in-process mode uses that,
since one session delivers to its own subscribers.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import zenoh

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"


def zenoh_config(listen: list[str] = (), connect: list[str] = (), config_file: str | Path | None = None,
                 mode: str = "peer") -> zenoh.Config:
    """A Zenoh config; a user's ``config_file`` (JSON5) is the base, our endpoints go on top."""
    config = zenoh.Config.from_file(str(config_file)) if config_file else zenoh.Config()
    config.insert_json5("mode", json.dumps(mode))
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("listen/endpoints", json.dumps(list(listen)))
    config.insert_json5("connect/endpoints", json.dumps(list(connect)))
    # Keep retrying a connect endpoint that is not up yet, instead of failing the open:
    # actors may start before their learner.
    config.insert_json5("connect/timeout_ms", "-1")
    config.insert_json5("connect/exit_on_failure", "false")
    for endpoint in listen:
        if "0.0.0.0" in endpoint or "[::]" in endpoint:
            print(f"zenrl: warning: listening on all interfaces ({endpoint}); anyone who can reach "
                  "this machine can publish into the run", file=sys.stderr)
    return config


def open_session(listen: list[str] = (), connect: list[str] = (), config_file: str | Path | None = None,
                 mode: str = "peer") -> zenoh.Session:
    """Open a session; use it as a context manager so it closes on every path."""
    return zenoh.open(zenoh_config(listen, connect, config_file, mode))


def reliable_publisher(session: zenoh.Session, key: str) -> zenoh.Publisher:
    """Trajectories and weights must not be dropped under load: BLOCK is the backpressure."""
    return session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK,
                                     reliability=zenoh.Reliability.RELIABLE)


def metrics_publisher(session: zenoh.Session, key: str) -> zenoh.Publisher:
    """Metrics are best effort: a slow watcher must never slow training."""
    return session.declare_publisher(key, congestion_control=zenoh.CongestionControl.DROP)


def pull_subscriber(session: zenoh.Session, key: str, capacity: int):
    """A bounded FIFO the consumer pulls from with ``try_recv``/``recv``."""
    return session.declare_subscriber(key, zenoh.handlers.FifoChannel(capacity))


def latest_subscriber(session: zenoh.Session, key: str, capacity: int = 1):
    """Keeps only the newest ``capacity`` samples: right for weights, where older ones are useless."""
    return session.declare_subscriber(key, zenoh.handlers.RingChannel(capacity))
