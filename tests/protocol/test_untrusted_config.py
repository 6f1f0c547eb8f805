"""A RunConfig from a stranger, which a joining actor builds from: one of another run, or one an actor
cannot afford, is refused; deep nesting is a ProtocolError, not a RecursionError; a value of the wrong
type is a one-line error."""
from __future__ import annotations

import json

import msgpack
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.protocol.test_untrusted_chunks import RUN
from zenrl.algos import get_algorithm
from zenrl.algos.config import actor_limits
from zenrl.protocol import SCHEMA_VERSION, ProtocolError, RunConfig, decode_run_config, encode_run_config


def config_payload(config_text: str, run_id: str = RUN) -> bytes:
    return msgpack.packb({"schema": SCHEMA_VERSION, "kind": "config", "run_id": run_id, "config": config_text})


@pytest.mark.parametrize("config, reason", [
    ({"algo": "ppo", "envs_per_actor": 1_000_000_000}, "out_of_range"),
    ({"algo": "ppo", "chunk_steps": 4096, "envs_per_actor": 4096}, "out_of_range"),
    ({"algo": "ppo", "actors": 5000}, "out_of_range"),
    ({"algo": "ppo", "hidden": "100000,100000"}, "out_of_range"),
    ({"algo": "ppo", "hidden": ",".join(["64"] * 50)}, "out_of_range"),
    ({"algo": "ppo", "envs_per_actor": "many"}, "bad_type"),
    ({"algo": "ppo", "envs_per_actor": 2.5}, "bad_type"),
    ({"algo": "ppo", "hidden": 64}, "bad_type"),
    ({"algo": "ppo", "run_id": "another-run"}, "wrong_run"),
])
def test_a_run_config_an_actor_cannot_afford_or_of_another_run_is_refused(config, reason):
    with pytest.raises(ProtocolError) as caught:
        decode_run_config(config_payload(json.dumps(config)), RUN, actor_limits())
    assert caught.value.reason == reason


@pytest.mark.parametrize("text", ["[" * 1000, "{\"a\": " * 100_000, "[" * 10_000 + "]" * 10_000])
def test_deeply_nested_config_json_is_a_protocol_error(text):
    with pytest.raises(ProtocolError):
        decode_run_config(config_payload(text), RUN, actor_limits())


@settings(max_examples=200, deadline=None)
@given(depth=st.integers(1, 5000), opener=st.sampled_from(["[", "{\"k\": ", "[{\"k\": "]), data=st.data())
def test_fuzz_nesting_inside_the_run_config_json(depth, opener, data):
    closer = {"[": "]", "{\"k\": ": "}", "[{\"k\": ": "}]"}[opener]
    text = opener * depth + data.draw(st.sampled_from(["1", "", "\"x\""])) + closer * data.draw(st.integers(0, depth))
    try:
        decode_run_config(config_payload(text), RUN, actor_limits())
    except ProtocolError:
        pass


def test_a_run_config_with_a_wrong_type_fails_validation_in_one_line():
    from zenrl.algos import ConfigError
    from zenrl.launch.options import config_from_dict
    config = decode_run_config(encode_run_config(RunConfig(RUN, {"algo": "ppo", "gamma": "high", "run_id": RUN})),
                               RUN, actor_limits()).config
    with pytest.raises(ConfigError, match="--gamma must be a number, got 'high'"):
        config_from_dict(config).validate()
    good = get_algorithm("ppo").config(run_id=RUN).to_dict()
    assert decode_run_config(encode_run_config(RunConfig(RUN, good)), RUN, actor_limits()).config == good
