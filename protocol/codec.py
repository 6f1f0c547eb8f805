"""msgpack encoding of zenrl's messages, and validation of everything decoded.

Arrays travel as ``{"dtype", "shape", "data"}`` with raw little-endian bytes;
nothing is ever pickled. A decoder trusts nothing: every field's type, every
array's dtype and shape (against each other and against the run's spaces),
every number's finiteness and every action's range is checked, and sizes are
bounded before anything large is allocated. Any failure raises
``ProtocolError`` whose ``reason`` is a short code fit for counting.
"""
from __future__ import annotations

import json
import math
from typing import Any, NamedTuple

import msgpack
import numpy as np

from .messages import SCHEMA_VERSION, Metrics, Progress, RunConfig, Stop, TrajectoryChunk, Weights

MAX_MESSAGE_BYTES = 64 * 1024 * 1024
MAX_METRICS_VALUES = 256
MAX_NAME_CHARS = 256


class ProtocolError(ValueError):
    """A message that does not decode to a valid zenrl message."""

    def __init__(self, reason: str, detail: str):
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


class ChunkLimits(NamedTuple):
    """What a valid trajectory chunk of this run looks like."""

    run_id: str
    obs_dim: int
    num_actions: int
    max_steps: int = 4096  # T
    max_envs: int = 4096  # N
    max_actors: int = 1024  # actor ids are 0 .. max_actors - 1, which bounds per-actor bookkeeping

    @property
    def max_bytes(self) -> int:
        """The largest encoding of a valid chunk: every array at its largest, plus room for the map."""
        steps, cells = self.max_steps, self.max_steps * self.max_envs
        floats = (steps + 1) * self.max_envs * self.obs_dim + cells * self.obs_dim + cells * 2  # obs, finals, r, logp
        return 4 * floats + 2 * cells + 12 * cells + 4096  # + terminated, truncated; episode returns, lengths

    @classmethod
    def for_run(cls, run_id: str, obs_dim: int, num_actions: int, chunk_steps: int, envs_per_actor: int):
        """The limits a run's learner applies: no chunk may be larger than its own actors make."""
        return cls(run_id, obs_dim, num_actions, max_steps=chunk_steps, max_envs=envs_per_actor)


# --- encoding -------------------------------------------------------------

def _pack_array(array: np.ndarray) -> dict:
    array = np.asarray(array, order="C")  # not ascontiguousarray, which makes a 0-d array 1-d
    return {"dtype": array.dtype.str, "shape": list(array.shape), "data": array.tobytes()}


def _pack(kind: str, body: dict) -> bytes:
    return msgpack.packb({"schema": SCHEMA_VERSION, "kind": kind, **body}, use_bin_type=True)


_CHUNK_ARRAYS = {
    # field -> the dtype it travels as
    "observations": np.dtype("<f4"),
    "actions": np.dtype("<i8"),
    "rewards": np.dtype("<f4"),
    "terminated": np.dtype("|b1"),
    "truncated": np.dtype("|b1"),
    "final_observations": np.dtype("<f4"),
    "behaviour_logp": np.dtype("<f4"),
    "episode_returns": np.dtype("<f4"),
    "episode_lengths": np.dtype("<i8"),
}


def encode_chunk(chunk: TrajectoryChunk) -> bytes:
    body: dict[str, Any] = {
        "run_id": chunk.run_id,
        "actor_id": int(chunk.actor_id),
        "seq": int(chunk.seq),
        "policy_version": int(chunk.policy_version),
    }
    for name, dtype in _CHUNK_ARRAYS.items():
        body[name] = _pack_array(np.asarray(getattr(chunk, name), dtype=dtype))
    return _pack("chunk", body)


def encode_weights(weights: Weights) -> bytes:
    arrays = {name: _pack_array(np.asarray(a, dtype="<f4")) for name, a in weights.arrays.items()}
    return _pack("weights", {"run_id": weights.run_id, "version": int(weights.version),
                             "env_steps": int(weights.env_steps), "arrays": arrays})


def encode_metrics(metrics: Metrics) -> bytes:
    return _pack("metrics", {
        "run_id": metrics.run_id, "role": metrics.role, "source_id": metrics.source_id,
        "host": metrics.host, "pid": int(metrics.pid), "timestamp": float(metrics.timestamp),
        "values": {str(k): float(v) for k, v in metrics.values.items()},
    })


def encode_progress(progress: Progress) -> bytes:
    return _pack("progress", {"run_id": progress.run_id, "version": int(progress.version),
                              "env_steps": int(progress.env_steps),
                              "consumed": [[int(a), int(s)] for a, s in progress.consumed.items()],
                              "received": [[int(a), int(s)] for a, s in progress.received.items()]})


def encode_run_config(run_config: RunConfig) -> bytes:
    return _pack("config", {"run_id": run_config.run_id, "config": json.dumps(run_config.config, sort_keys=True)})


def encode_stop(stop: Stop) -> bytes:
    return _pack("stop", {"run_id": stop.run_id, "reason": stop.reason})


# --- decoding -------------------------------------------------------------

def _unpack(payload: bytes, kind: str, run_id: str | None) -> dict:
    if not isinstance(payload, (bytes, bytearray, memoryview)):
        raise ProtocolError("bad_type", f"payload is {type(payload).__name__}, not bytes")
    if len(payload) > MAX_MESSAGE_BYTES:
        raise ProtocolError("too_large", f"{len(payload)} bytes > limit {MAX_MESSAGE_BYTES}")
    try:
        # The max_* limits make msgpack refuse oversized declared lengths before
        # allocating; ext types (which could smuggle anything) are refused outright.
        message = msgpack.unpackb(
            payload, raw=False, strict_map_key=True, use_list=True,
            max_str_len=1 << 20, max_bin_len=MAX_MESSAGE_BYTES,
            max_array_len=1 << 16, max_map_len=1 << 12, max_ext_len=0, ext_hook=_refuse_ext,
        )
    except ProtocolError:
        raise
    except Exception as exc:  # msgpack raises many types for malformed input
        raise ProtocolError("malformed", f"not valid msgpack ({type(exc).__name__}: {exc})") from None
    if not isinstance(message, dict):
        raise ProtocolError("malformed", "top level is not a map")
    if message.get("schema") != SCHEMA_VERSION:
        raise ProtocolError("schema", f"schema version {message.get('schema')!r}, expected {SCHEMA_VERSION}")
    if message.get("kind") != kind:
        raise ProtocolError("wrong_kind", f"message kind {message.get('kind')!r}, expected {kind!r}")
    if run_id is not None and message.get("run_id") != run_id:
        raise ProtocolError("wrong_run", f"run id {message.get('run_id')!r}, expected {run_id!r}")
    return message


def _refuse_ext(code: int, data: bytes):
    raise ProtocolError("malformed", f"msgpack extension type {code} is not allowed")


def _field(message: dict, name: str, kind: type | tuple[type, ...]):
    if name not in message:
        raise ProtocolError("missing_field", f"no field {name!r}")
    value = message[name]
    if not isinstance(value, kind) or isinstance(value, bool) and kind is int:
        raise ProtocolError("bad_type", f"{name} is {type(value).__name__}")
    return value


def _int(message: dict, name: str, low: int = 0, high: int = 2**62) -> int:
    value = _field(message, name, int)
    if not low <= value <= high:
        raise ProtocolError("out_of_range", f"{name}={value} not in [{low}, {high}]")
    return value


def _name(message: dict, name: str) -> str:
    value = _field(message, name, str)
    if not 0 < len(value) <= MAX_NAME_CHARS:
        raise ProtocolError("bad_value", f"{name} has {len(value)} characters")
    return value


def _array(packed: Any, name: str, dtype: np.dtype, shape: tuple[int | None, ...]) -> np.ndarray:
    """An array whose dtype is exactly ``dtype`` and whose shape matches ``shape``
    (None matches any size). Checked before the bytes are viewed."""
    if not isinstance(packed, dict) or set(packed) != {"dtype", "shape", "data"}:
        raise ProtocolError("bad_array", f"{name} is not a packed array")
    if packed["dtype"] != dtype.str:
        raise ProtocolError("bad_dtype", f"{name} has dtype {packed['dtype']!r}, expected {dtype.str!r}")
    got = packed["shape"]
    if (not isinstance(got, list) or len(got) != len(shape)
            or not all(isinstance(d, int) and not isinstance(d, bool) and d >= 0 for d in got)):
        raise ProtocolError("bad_shape", f"{name} has shape {got!r}, expected {len(shape)} dims")
    for got_dim, want in zip(got, shape):
        if want is not None and got_dim != want:
            raise ProtocolError("bad_shape", f"{name} has shape {tuple(got)}, expected {shape}")
    data = packed["data"]
    if not isinstance(data, bytes) or len(data) != math.prod(got) * dtype.itemsize:
        raise ProtocolError("bad_array", f"{name}: data length does not match shape {tuple(got)}")
    return np.frombuffer(data, dtype=dtype).reshape(got)


def _finite(array: np.ndarray, name: str) -> None:
    if not np.isfinite(array).all():
        raise ProtocolError("not_finite", f"{name} holds NaN or infinite values")


def decode_chunk(payload: bytes, limits: ChunkLimits) -> TrajectoryChunk:
    if isinstance(payload, (bytes, bytearray, memoryview)) and len(payload) > limits.max_bytes:
        raise ProtocolError("too_large", f"{len(payload)} bytes > limit {limits.max_bytes} for this run's chunks")
    m = _unpack(payload, "chunk", limits.run_id)
    actor_id = _int(m, "actor_id", 0, limits.max_actors - 1)
    seq = _int(m, "seq")
    version = _int(m, "policy_version")
    shape = _field(m, "actions", dict).get("shape")
    if not (isinstance(shape, list) and len(shape) == 2 and all(isinstance(d, int) for d in shape)):
        raise ProtocolError("bad_shape", "actions must be (T, N)")
    steps, envs = shape
    if not (1 <= steps <= limits.max_steps and 1 <= envs <= limits.max_envs):
        raise ProtocolError("too_large", f"chunk of {steps} steps x {envs} envs exceeds "
                                         f"{limits.max_steps} x {limits.max_envs}")
    dim = limits.obs_dim
    arrays = {
        "observations": _array(m.get("observations"), "observations", _CHUNK_ARRAYS["observations"],
                               (steps + 1, envs, dim)),
        "actions": _array(m.get("actions"), "actions", _CHUNK_ARRAYS["actions"], (steps, envs)),
        "rewards": _array(m.get("rewards"), "rewards", _CHUNK_ARRAYS["rewards"], (steps, envs)),
        "terminated": _array(m.get("terminated"), "terminated", _CHUNK_ARRAYS["terminated"], (steps, envs)),
        "truncated": _array(m.get("truncated"), "truncated", _CHUNK_ARRAYS["truncated"], (steps, envs)),
        "behaviour_logp": _array(m.get("behaviour_logp"), "behaviour_logp", _CHUNK_ARRAYS["behaviour_logp"],
                                 (steps, envs)),
    }
    num_truncated = int(arrays["truncated"].sum())
    arrays["final_observations"] = _array(m.get("final_observations"), "final_observations",
                                          _CHUNK_ARRAYS["final_observations"], (num_truncated, dim))
    episodes = _array(m.get("episode_returns"), "episode_returns", _CHUNK_ARRAYS["episode_returns"], (None,))
    if len(episodes) > steps * envs:
        raise ProtocolError("too_large", f"{len(episodes)} finished episodes in a chunk of {steps * envs} steps")
    arrays["episode_returns"] = episodes
    arrays["episode_lengths"] = _array(m.get("episode_lengths"), "episode_lengths",
                                       _CHUNK_ARRAYS["episode_lengths"], (len(episodes),))
    for name in ("observations", "rewards", "final_observations", "episode_returns"):
        _finite(arrays[name], name)
    if not (np.isfinite(arrays["behaviour_logp"]).all() and (arrays["behaviour_logp"] <= 1e-5).all()):
        raise ProtocolError("bad_value", "behaviour_logp must be finite log-probabilities <= 0")
    actions = arrays["actions"]
    if actions.size and (actions.min() < 0 or actions.max() >= limits.num_actions):
        raise ProtocolError("bad_action", f"actions outside [0, {limits.num_actions})")
    if episodes.size and (arrays["episode_lengths"].min() < 1):
        raise ProtocolError("bad_value", "episode_lengths must be >= 1")
    return TrajectoryChunk(run_id=limits.run_id, actor_id=actor_id, seq=seq, policy_version=version, **arrays)


def decode_weights(payload: bytes, run_id: str, expected_shapes: dict[str, tuple[int, ...]] | None) -> Weights:
    """Weights whose names and shapes equal ``expected_shapes`` (when given) and whose values are finite."""
    m = _unpack(payload, "weights", run_id)
    version = _int(m, "version")
    env_steps = _int(m, "env_steps")
    packed = _field(m, "arrays", dict)
    if expected_shapes is not None and set(packed) != set(expected_shapes):
        missing = sorted(set(expected_shapes) - set(packed))
        extra = sorted(set(packed) - set(expected_shapes))
        raise ProtocolError("bad_weights", f"parameter names differ (missing {missing}, unexpected {extra})")
    arrays = {}
    for name, value in packed.items():
        shape = expected_shapes[name] if expected_shapes is not None else (None,) * len(value.get("shape", ()))
        arrays[name] = _array(value, name, np.dtype("<f4"), tuple(shape))
        _finite(arrays[name], name)
    return Weights(run_id=run_id, version=version, env_steps=env_steps, arrays=arrays)


def decode_metrics(payload: bytes, run_id: str | None = None) -> Metrics:
    m = _unpack(payload, "metrics", run_id)
    values = _field(m, "values", dict)
    if len(values) > MAX_METRICS_VALUES:
        raise ProtocolError("too_large", f"{len(values)} metric values > {MAX_METRICS_VALUES}")
    for key, value in values.items():
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            raise ProtocolError("bad_type", f"metric {key!r} is {type(value).__name__}")
    return Metrics(run_id=_name(m, "run_id"), role=_name(m, "role"), source_id=_name(m, "source_id"),
                   host=_field(m, "host", str), pid=_int(m, "pid"),
                   timestamp=float(_field(m, "timestamp", (int, float))),
                   values={str(k): float(v) for k, v in values.items()})


def decode_progress(payload: bytes, run_id: str) -> Progress:
    m = _unpack(payload, "progress", run_id)
    return Progress(run_id=run_id, version=_int(m, "version"), env_steps=_int(m, "env_steps"),
                    consumed=_seq_by_actor(m, "consumed"), received=_seq_by_actor(m, "received"))


def _seq_by_actor(m: dict, name: str) -> dict[int, int]:
    seqs = {}
    for pair in _field(m, name, list):
        if (not isinstance(pair, list) or len(pair) != 2
                or not all(isinstance(x, int) and not isinstance(x, bool) and x >= -1 for x in pair)):
            raise ProtocolError("bad_value", f"{name} must be a list of [actor_id, seq] pairs")
        seqs[pair[0]] = pair[1]
    return seqs


def decode_run_config(payload: bytes, run_id: str) -> RunConfig:
    m = _unpack(payload, "config", run_id)
    text = _field(m, "config", str)
    try:
        config = json.loads(text)
    except ValueError as exc:
        raise ProtocolError("malformed", f"config is not JSON ({exc})") from None
    if not isinstance(config, dict) or not all(isinstance(v, (str, int, float, bool)) for v in config.values()):
        raise ProtocolError("bad_value", "config must be a flat JSON object of strings, numbers and booleans")
    return RunConfig(run_id=run_id, config=config)


def decode_stop(payload: bytes, run_id: str) -> Stop:
    m = _unpack(payload, "stop", run_id)
    return Stop(run_id=run_id, reason=_field(m, "reason", str))
