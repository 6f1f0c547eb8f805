"""The one place zenrl opens Zenoh sessions and declares its publishers and subscribers.

Sessions are peers with multicast scouting off and explicit endpoints, so a
run only ever talks to the addresses it was given. A session with neither
``listen`` nor ``connect`` opens no socket at all: in-process mode uses that,
since one session delivers to its own subscribers.
"""
from __future__ import annotations

import ipaddress
import json
import socket
import sys
import threading
from collections import OrderedDict, deque
from collections.abc import Callable, Hashable
from pathlib import Path

import zenoh

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"
# Zenoh's own cap on one reassembled message (its default is 1 GiB); the codec's cap is the same.
MAX_TRANSPORT_MESSAGE_BYTES = 64 * 1024 * 1024


def zenoh_config(listen: list[str] = (), connect: list[str] = (), config_file: str | Path | None = None,
                 mode: str = "peer") -> zenoh.Config:
    """A Zenoh config; a user's ``config_file`` (JSON5) is the base, our endpoints go on top."""
    config = zenoh.Config.from_file(str(config_file)) if config_file else zenoh.Config()
    config.insert_json5("mode", json.dumps(mode))
    config.insert_json5("scouting/multicast/enabled", "false")
    # A router's or peer's open otherwise spends this long (500 ms) scouting for others, of which,
    # without multicast, there are none: its connect endpoints are dialled, and retried, either way
    config.insert_json5("scouting/delay", "0")
    config.insert_json5("listen/endpoints", json.dumps(list(listen)))
    config.insert_json5("connect/endpoints", json.dumps(list(connect)))
    # Keep retrying a connect endpoint that is not up yet, instead of failing the open:
    # actors may start before their learner.
    config.insert_json5("connect/timeout_ms", "-1")
    config.insert_json5("connect/exit_on_failure", "false")
    config.insert_json5("transport/link/rx/max_message_size", str(MAX_TRANSPORT_MESSAGE_BYTES))
    # No shared memory: zenrl's payloads are plain bytes that never use it, and a session's segments in
    # /dev/shm outlive a process killed with SIGKILL and stay mapped in its peers
    config.insert_json5("transport/shared_memory/enabled", "false")
    for endpoint in listen:
        if listens_on_all_interfaces(endpoint):
            print(f"zenrl: warning: listening on all interfaces ({endpoint}); anyone who can reach "
                  "this machine can publish into the run", file=sys.stderr)
    return config


def endpoint_parts(endpoint: str) -> tuple[str, str, str]:
    """(protocol, host, port) of <protocol>/<host>:<port>[?metadata][#options], as text: tcp/[::1]:7447 is
    ("tcp", "::1", "7447")."""
    protocol, _, address = endpoint.partition("/")
    host, _, port = address.partition("#")[0].partition("?")[0].rpartition(":")
    return protocol, host.strip("[]"), port


def listens_on_all_interfaces(endpoint: str) -> bool:
    """Whether listening on ``endpoint`` takes every interface: its host, parsed as an address, is the
    unspecified one, however it is spelled (0.0.0.0, 0, [::], [::0], [0:0:0:0:0:0:0:0], [::ffff:0.0.0.0]).
    A name is resolved as the listener would resolve it (a name that does not resolve cannot be listened on)."""
    _, host, _ = endpoint_parts(endpoint)
    return any(_unspecified(address) for address in _addresses(host.partition("%")[0]))


def _addresses(host: str) -> list[str]:
    try:
        return [str(ipaddress.ip_address(host))]
    except ValueError:
        pass
    try:  # the C library's spellings of an IPv4 address that ipaddress refuses: 0, 0x0, 0.0, 000.0.0.0
        return [socket.inet_ntoa(socket.inet_aton(host))]
    except OSError:
        pass
    try:
        return [info[4][0].partition("%")[0] for info in socket.getaddrinfo(host, None)]
    except (OSError, UnicodeError):
        return []


def _unspecified(text: str) -> bool:
    address = ipaddress.ip_address(text)
    mapped = getattr(address, "ipv4_mapped", None)
    return address.is_unspecified or (mapped is not None and mapped.is_unspecified)


def open_session(listen: list[str] = (), connect: list[str] = (), config_file: str | Path | None = None,
                 mode: str = "peer") -> zenoh.Session:
    """Open a session; use it as a context manager so it closes on every path."""
    return zenoh.open(zenoh_config(listen, connect, config_file, mode))


def open_hub(listen: list[str], connect: list[str] = (), config_file: str | Path | None = None) -> zenoh.Session:
    """The learner's session: a Zenoh router, so it forwards between the sessions connected to
    it and a watcher that connects to the learner also sees every actor's metrics."""
    return open_session(listen, connect, config_file, mode="router")


class Unreachable(ConnectionError):
    """A client session that could not be opened before its deadline."""


def open_client(connect: list[str], config_file: str | Path | None = None,
                wait_s: float | None = None) -> zenoh.Session:
    """Actors, watchers and recorders: clients of the learner (or of a ``zenrl router``). A client
    keeps reconnecting when its link drops. (Peers would not hear each other through a router.)

    A client session opens only once it has reached an endpoint. ``wait_s``: give up after that long,
    with Unreachable naming the endpoints and the likely causes; None keeps trying forever (an open
    that follows one which has just reached the learner)."""
    config = zenoh_config(connect=connect, config_file=config_file, mode="client")
    if wait_s is None:
        return zenoh.open(config)
    config.insert_json5("connect/timeout_ms", str(max(1, int(wait_s * 1000))))
    config.insert_json5("connect/exit_on_failure", "true")
    try:
        return zenoh.open(config)
    except zenoh.ZError:
        raise Unreachable(f"could not reach {', '.join(connect)} within {wait_s:.0f} s: nothing listens there (is the "
                          "learner or router running, on that host and port?), or it refused this session's "
                          "credentials (--zenoh-config)") from None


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


class BoundedInbox:
    """What a subscriber receives, held for a consumer that pulls with ``try_recv``: at most
    ``capacity`` payloads in all, none larger than ``max_bytes``, queued and drained per source key.

    Zenoh's own FIFO handler blocks the network when full; this one never does. Each key a payload
    arrives on (``traj/<actor_id>``) has its own queue, and ``try_recv`` takes from them in turn, so a
    publisher flooding one key is served no faster than an actor on another. When the inbox is full
    the oldest payload of the longest queue goes, counted in ``dropped_oldest``: the flooder's own, not
    the actors' who stay inside their credit window. ``source(key)`` names a key's source, or returns
    None for a key no valid publisher uses (``traj/rogue``): those payloads are counted in ``bad_key``
    and never queued, so the number of queues is bounded by the sources there can be. A payload that
    is too large is counted in ``too_large`` and never copied. Either way the consumer's memory stays
    bounded by ``capacity * max_bytes``.

        inbox = BoundedInbox(session, keys.all_traj, capacity=256, max_bytes=limit, source=actor_of_key)
        while (item := inbox.try_recv_from()) is not None:
            source, payload = item
            handle(payload, source)
    """

    def __init__(self, session: zenoh.Session, key: str, capacity: int, max_bytes: int,
                 source: Callable[[str], Hashable | None] = str):
        self.capacity, self.max_bytes, self.source = capacity, max_bytes, source
        self.dropped_oldest = 0
        self.too_large = 0
        self.bad_key = 0
        self._queues: OrderedDict[Hashable, deque[bytes]] = OrderedDict()  # drained front to back, in turn
        self._size = 0
        self._lock = threading.Lock()
        self._subscriber = session.declare_subscriber(key, self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        if len(sample.payload) > self.max_bytes:
            self.too_large += 1
            return
        source = self.source(str(sample.key_expr))
        if source is None:
            self.bad_key += 1
            return
        payload = sample.payload.to_bytes()
        with self._lock:
            if self._size >= self.capacity:
                self._drop_from_longest(prefer=source)
            self._queues.setdefault(source, deque()).append(payload)
            self._size += 1

    def _drop_from_longest(self, prefer: Hashable) -> None:
        """Drop the oldest payload of the longest queue (on a tie, ``prefer``'s own); a queue left
        empty goes, so that the queues never outnumber the payloads held."""
        victim = max(self._queues, key=lambda source: len(self._queues[source]))
        if prefer in self._queues and len(self._queues[prefer]) == len(self._queues[victim]):
            victim = prefer
        queue = self._queues[victim]
        queue.popleft()
        if not queue:
            del self._queues[victim]
        self._size -= 1
        self.dropped_oldest += 1

    def try_recv_from(self) -> tuple[Hashable, bytes] | None:
        """The next (source, payload), taking one from each source's queue in turn."""
        with self._lock:
            while self._queues:
                source, queue = next(iter(self._queues.items()))
                if not queue:
                    del self._queues[source]  # empty queues go, so their number stays small
                    continue
                self._queues.move_to_end(source)
                self._size -= 1
                return source, queue.popleft()
            return None

    def try_recv(self) -> bytes | None:
        item = self.try_recv_from()
        return None if item is None else item[1]

    def __len__(self) -> int:
        return self._size

    def undeclare(self) -> None:
        self._subscriber.undeclare()
