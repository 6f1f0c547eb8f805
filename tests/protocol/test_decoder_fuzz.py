"""Property-based tests of the decoders: whatever bytes arrive, the answer is a valid message or a
ProtocolError, and declared sizes never make the decoder allocate (so no payload makes it slow)."""
from __future__ import annotations

import tracemalloc

import msgpack
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.helpers import CODECS, LIMITS, WEIGHT_SHAPES, make_chunk
from zenrl.protocol import ProtocolError, decode_chunk, encode_chunk

VALID = {kind: codec.encode(codec.sample) for kind, codec in CODECS.items()}

# No deadline per example: on a busy machine an example may take seconds; a decoder that hangs still
# fails, at the suite's timeout
FAST = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])

# Any msgpack-able value, nested: what a hostile publisher can put in any field.
msgpack_values = st.recursive(
    st.none() | st.booleans() | st.integers(-2**63, 2**64 - 1) | st.floats() | st.text(max_size=20)
    | st.binary(max_size=64),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=12,
)


def assert_valid_or_protocol_error(kind: str, payload: bytes) -> None:
    try:
        message = CODECS[kind].decode(payload)
    except ProtocolError as exc:
        assert exc.reason and isinstance(exc.reason, str)
        return
    assert isinstance(message, type(CODECS[kind].sample))
    if kind == "chunk":  # a chunk that decodes is internally consistent
        steps, envs = message.actions.shape
        assert message.observations.shape == (steps + 1, envs, LIMITS.obs_dim)
        assert len(message.final_observations) == int(message.truncated.sum())
        assert np.isfinite(message.rewards).all() and np.isfinite(message.observations).all()
        assert ((message.actions >= 0) & (message.actions < LIMITS.num_actions)).all()
    if kind == "weights":
        assert {k: v.shape for k, v in message.arrays.items()} == WEIGHT_SHAPES
        assert all(np.isfinite(v).all() for v in message.arrays.values())


@FAST
@given(kind=st.sampled_from(sorted(CODECS)), payload=st.binary(max_size=2048))
def test_arbitrary_bytes(kind, payload):
    assert_valid_or_protocol_error(kind, payload)


@FAST
@given(kind=st.sampled_from(sorted(CODECS)), data=st.data())
def test_byte_level_mutations_of_valid_messages(kind, data):
    payload = bytearray(VALID[kind])
    for _ in range(data.draw(st.integers(1, 8))):
        op = data.draw(st.sampled_from(["flip", "truncate", "insert", "delete"]))
        at = data.draw(st.integers(0, max(len(payload) - 1, 0)))
        if op == "flip" and payload:
            payload[at] ^= data.draw(st.integers(1, 255))
        elif op == "truncate":
            del payload[at:]
        elif op == "insert":
            payload[at:at] = data.draw(st.binary(min_size=1, max_size=16))
        elif payload:
            del payload[at:at + data.draw(st.integers(1, 16))]
    assert_valid_or_protocol_error(kind, bytes(payload))


def _paths(value, prefix=()):
    """Every path to a value inside nested maps and lists."""
    yield prefix
    if isinstance(value, dict):
        for k, v in value.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from _paths(v, prefix + (i,))


@FAST
@given(kind=st.sampled_from(sorted(CODECS)), data=st.data())
def test_field_level_mutations_of_valid_messages(kind, data):
    """Replace any field, at any depth (an array's dtype, shape or bytes, a version, a map key's
    value), with any msgpack value."""
    message = msgpack.unpackb(VALID[kind], raw=False)
    paths = [p for p in _paths(message) if p]
    path = data.draw(st.sampled_from(paths))
    parent = message
    for step in path[:-1]:
        parent = parent[step]
    parent[path[-1]] = data.draw(msgpack_values)
    assert_valid_or_protocol_error(kind, msgpack.packb(message, use_bin_type=True))


@FAST
@given(data=st.data())
def test_chunk_array_contents_mutated_with_valid_layout(data):
    """Valid layout, hostile numbers: NaN, infinities and out-of-range actions never get through."""
    chunk = make_chunk()
    name = data.draw(st.sampled_from(["observations", "rewards", "actions", "behaviour_logp", "final_observations",
                                      "episode_returns", "episode_lengths"]))
    array = np.array(getattr(chunk, name))
    flat = array.reshape(-1)
    index = data.draw(st.integers(0, len(flat) - 1))
    if array.dtype.kind == "f":
        flat[index] = data.draw(st.floats(width=32))
    else:
        flat[index] = data.draw(st.integers(-2**63, 2**63 - 1))
    assert_valid_or_protocol_error("chunk", encode_chunk(chunk._replace(**{name: array})))


def test_declared_sizes_are_checked_before_allocating():
    """An array that claims a terabyte, or a msgpack bin longer than the payload, costs nothing."""
    message = msgpack.unpackb(VALID["chunk"], raw=False)
    message["observations"]["shape"] = [2**20, 2**20, 6]
    huge_array = msgpack.packb(message, use_bin_type=True)
    huge_bin = b"\x82\xa6schema\x01\xa4kind\xc6\xff\xff\xff\xf0"  # bin32 claiming 4 GiB, then nothing
    tracemalloc.start()
    for payload in (huge_array, huge_bin):
        try:
            decode_chunk(payload, LIMITS)
        except ProtocolError:
            pass
        else:
            raise AssertionError("accepted")
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak < 4 * 1024 * 1024, f"decoder allocated {peak} bytes"
