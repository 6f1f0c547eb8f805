"""The Zenoh sessions zenrl opens: what they leave on the machine."""
from __future__ import annotations

import time
from pathlib import Path

from tests.helpers import EVENT_S, free_endpoint
from zenrl.protocol.session import open_client, open_hub

SHM = Path("/dev/shm")


def zenoh_segments() -> set[str]:
    return {p.name for p in SHM.glob("*.zenoh")} if SHM.is_dir() else set()


def test_a_hub_and_its_client_make_no_shared_memory_segments():
    """A process killed with SIGKILL cannot remove its segments, and its peers keep them mapped: each
    actor restart would grow the learner's memory (docs/benchmarks.md#a-long-run)."""
    before = zenoh_segments()
    endpoint = free_endpoint()
    with open_hub([endpoint]) as hub, open_client([endpoint]) as client:
        received = []
        subscriber = hub.declare_subscriber("zenrl/test/shm", lambda sample: received.append(sample))
        deadline = time.monotonic() + EVENT_S
        while not received and time.monotonic() < deadline:
            client.put("zenrl/test/shm", b"x" * 100_000)
            time.sleep(0.05)
        subscriber.undeclare()
        assert received, "the client's message never reached the hub"
        made = zenoh_segments() - before
    assert not made, made
