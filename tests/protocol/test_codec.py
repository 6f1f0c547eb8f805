"""The msgpack codec: round trips, and one rejection per kind of malformed input."""
from __future__ import annotations

import msgpack
import numpy as np
import pytest

from tests.helpers import LIMITS, RUN, make_chunk
from zenrl.algos.config import actor_limits
from zenrl.protocol import (
    SCHEMA_VERSION,
    Metrics,
    Progress,
    ProtocolError,
    RunConfig,
    Stop,
    Weights,
    decode_chunk,
    decode_metrics,
    decode_progress,
    decode_run_config,
    decode_stop,
    decode_weights,
    encode_chunk,
    encode_metrics,
    encode_progress,
    encode_run_config,
    encode_stop,
    encode_weights,
)
from zenrl.protocol.codec import MAX_MESSAGE_BYTES, ChunkLimits, ConfigLimits


def test_chunk_round_trip_keeps_every_field():
    chunk = make_chunk()
    back = decode_chunk(encode_chunk(chunk), LIMITS)
    for name, value in chunk._asdict().items():
        got = getattr(back, name)
        if isinstance(value, np.ndarray):
            assert got.dtype == np.asarray(value).dtype or got.dtype.kind == np.asarray(value).dtype.kind
            np.testing.assert_array_equal(got, value)
        else:
            assert got == value


def test_next_observations_use_final_obs_at_truncation_only():
    chunk = make_chunk()
    nxt = chunk.next_observations()
    np.testing.assert_array_equal(nxt[1, 2], chunk.final_observations[0])
    np.testing.assert_array_equal(nxt[2, 0], chunk.observations[3, 0])  # terminated: left as is, masked later
    np.testing.assert_array_equal(nxt[0], chunk.observations[1])


def test_weights_metrics_progress_config_stop_round_trip():
    arrays = {"a.weight": np.arange(6, dtype=np.float32).reshape(2, 3), "a.bias": np.zeros(2, np.float32),
              "norm.count": np.array(7.0, np.float32)}  # a 0-d buffer stays 0-d
    w = decode_weights(encode_weights(Weights(RUN, 5, 1234, arrays)), RUN,
                       {"a.weight": (2, 3), "a.bias": (2,), "norm.count": ()})
    assert (w.version, w.env_steps) == (5, 1234)
    np.testing.assert_array_equal(w.arrays["a.weight"], arrays["a.weight"])
    assert w.arrays["norm.count"].shape == () and w.arrays["norm.count"] == 7.0
    m = decode_metrics(encode_metrics(Metrics(RUN, "actor", "0", "host", 42, 1.5, {"x": 1, "y": 2.5})))
    assert m.values == {"x": 1.0, "y": 2.5} and m.role == "actor" and m.pid == 42
    p = decode_progress(encode_progress(Progress(RUN, 3, 99, {0: 4, 2: -1}, {0: 6, 2: 0})), RUN)
    assert p.consumed == {0: 4, 2: -1} and p.received == {0: 6, 2: 0} and p.version == 3
    c = decode_run_config(encode_run_config(RunConfig(RUN, {"algo": "ppo", "gamma": 0.99})), RUN, actor_limits())
    assert c.config == {"algo": "ppo", "gamma": 0.99}
    assert decode_stop(encode_stop(Stop(RUN, "done")), RUN).reason == "done"


def _mutate(chunk_payload: bytes, **changes) -> bytes:
    message = msgpack.unpackb(chunk_payload, raw=False)
    for key, value in changes.items():
        if value is None:
            del message[key]
        else:
            message[key] = value
    return msgpack.packb(message, use_bin_type=True)


def _packed(array) -> dict:
    array = np.ascontiguousarray(array)
    return {"dtype": array.dtype.str, "shape": list(array.shape), "data": array.tobytes()}


GOOD = encode_chunk(make_chunk())


@pytest.mark.parametrize("payload, reason", [
    (b"\x00\x01garbage", "malformed"),
    (GOOD[: len(GOOD) // 2], "malformed"),
    (msgpack.packb([1, 2, 3]), "malformed"),
    (_mutate(GOOD, schema=SCHEMA_VERSION + 1), "schema"),
    (_mutate(GOOD, kind="weights"), "wrong_kind"),
    (_mutate(GOOD, run_id="another-run"), "wrong_run"),
    (_mutate(GOOD, seq=None), "missing_field"),
    (_mutate(GOOD, seq="7"), "bad_type"),
    (_mutate(GOOD, seq=-1), "out_of_range"),
    (_mutate(GOOD, observations=_packed(np.zeros((5, 3, 7), np.float32))), "bad_shape"),
    (_mutate(GOOD, observations=_packed(np.zeros((5, 3, 6), np.float64))), "bad_dtype"),
    (_mutate(GOOD, rewards=_packed(np.zeros((4, 2), np.float32))), "bad_shape"),
    (_mutate(GOOD, rewards=_packed(np.full((4, 3), np.nan, np.float32))), "not_finite"),
    (_mutate(GOOD, observations=_packed(np.full((5, 3, 6), np.inf, np.float32))), "not_finite"),
    (_mutate(GOOD, actions=_packed(np.full((4, 3), 3, np.int64))), "bad_action"),
    (_mutate(GOOD, actions=_packed(np.full((4, 3), -1, np.int64))), "bad_action"),
    (_mutate(GOOD, actions=_packed(np.zeros((100_000, 3), np.int64))), "too_large"),
    (_mutate(GOOD, final_observations=_packed(np.zeros((2, 6), np.float32))), "bad_shape"),
    (_mutate(GOOD, behaviour_logp=_packed(np.ones((4, 3), np.float32))), "bad_value"),
    (_mutate(GOOD, episode_lengths=_packed(np.zeros(2, np.int64))), "bad_value"),
    (_mutate(GOOD, rewards={"dtype": "<f4", "shape": [4, 3], "data": b"\x00" * 5}), "bad_array"),
    (_mutate(GOOD, rewards=[1.0, 2.0]), "bad_array"),
    (msgpack.packb(msgpack.ExtType(1, b"x")), "malformed"),
])
def test_chunk_rejections_name_the_reason(payload, reason):
    with pytest.raises(ProtocolError) as caught:
        decode_chunk(payload, LIMITS)
    assert caught.value.reason == reason, caught.value


def test_oversized_payload_is_refused_before_unpacking():
    with pytest.raises(ProtocolError) as caught:
        decode_chunk(b"\x00" * (MAX_MESSAGE_BYTES + 1), LIMITS)
    assert caught.value.reason == "too_large"


def test_declared_huge_array_is_refused_without_allocating():
    # a 2^40-element shape with tiny data must fail on the length check, not try to allocate
    payload = _mutate(GOOD, actions={"dtype": "<i8", "shape": [1 << 20, 1 << 20], "data": b""})
    with pytest.raises(ProtocolError) as caught:
        decode_chunk(payload, ChunkLimits(RUN, 6, 3))
    assert caught.value.reason == "too_large"


def test_weights_that_do_not_fit_the_network_are_rejected():
    good = {"w": np.zeros((2, 3), np.float32)}
    with pytest.raises(ProtocolError, match="names differ"):
        decode_weights(encode_weights(Weights(RUN, 1, 0, {"v": good["w"]})), RUN, {"w": (2, 3)})
    with pytest.raises(ProtocolError) as caught:
        decode_weights(encode_weights(Weights(RUN, 1, 0, {"w": np.zeros((3, 2), np.float32)})), RUN, {"w": (2, 3)})
    assert caught.value.reason == "bad_shape"
    with pytest.raises(ProtocolError) as caught:
        decode_weights(encode_weights(Weights(RUN, 1, 0, {"w": np.full((2, 3), np.nan, np.float32)})), RUN,
                       {"w": (2, 3)})
    assert caught.value.reason == "not_finite"


def test_metrics_with_non_numeric_values_are_rejected():
    payload = msgpack.packb({"schema": SCHEMA_VERSION, "kind": "metrics", "run_id": RUN, "role": "actor",
                             "source_id": "0", "host": "h", "pid": 1, "timestamp": 0.0, "values": {"x": "high"}})
    with pytest.raises(ProtocolError) as caught:
        decode_metrics(payload)
    assert caught.value.reason == "bad_type"


def test_episode_steps_must_lie_inside_the_time_limit_and_agree_with_the_episodes_that_end():
    limits = ChunkLimits(RUN, obs_dim=6, num_actions=3, max_episode_steps=500)
    chunk = make_chunk(steps=4, envs=3, truncate_at=None, terminate_at=(2, 0), episode_steps=np.array([7, 0, 499]))
    assert decode_chunk(encode_chunk(chunk), limits).episode_lengths.tolist() == [10]  # 7 before, 3 here
    for steps, reason in ((np.array([7, 0, 500]), "outside"), (np.array([7, -1, 0]), "outside"),
                          (np.array([8, 0, 0]), "do not match")):
        bad = chunk._replace(episode_steps=steps)
        with pytest.raises(ProtocolError, match=reason) as refused:
            decode_chunk(encode_chunk(bad), limits)
        assert refused.value.reason == "bad_episodes"


def test_the_config_limits_are_data_the_codec_is_given():
    limits = ConfigLimits(ints={"width": 10}, chars={"name": 3}, sizes={"layers": (2, 8)}, cells=(("a", "b"), 100))

    def decode(config):
        return decode_run_config(encode_run_config(RunConfig(RUN, config)), RUN, limits).config

    good = {"width": 10, "name": "abc", "layers": "8,8", "a": 10, "b": 10}
    assert decode(good) == good
    for bad in ({"width": 11}, {"width": "10"}, {"name": "abcd"}, {"layers": "8,8,8"}, {"layers": "9"},
                {"a": 11, "b": 10}):
        with pytest.raises(ProtocolError):
            decode(bad)


def test_an_actor_accepts_what_the_config_fields_declare():
    from zenrl.protocol.codec import MAX_ACTORS
    limits = actor_limits()
    assert limits.ints == {"actors": MAX_ACTORS, "envs_per_actor": 4096, "chunk_steps": 4096, "lead_chunks": 4096,
                           "torch_threads": 256}
    assert limits.chars == {"algo": 256, "env_id": 256, "env_kwargs": 2048, "hidden": 256}
    assert limits.sizes == {"hidden": (8, 2048)}


def test_msgpack_extension_types_are_refused():
    import msgpack

    from zenrl.protocol import ProtocolError, decode_stop
    payload = msgpack.packb({"schema": 1, "kind": "stop", "run_id": "r", "reason": msgpack.ExtType(1, b"x")})
    with pytest.raises(ProtocolError) as error:
        decode_stop(payload, "r")
    assert error.value.reason == "malformed"
