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
# A metrics message's "row": none (live metrics), or the kind of the metrics.csv row it carries
METRICS_ROWS = ("", "episode", "update", "eval")
MAX_NAME_CHARS = 256
MAX_LABEL_CHARS = 64  # a metrics message's role, source id, host and value names: they reach terminals and CSV rows
MAX_SEQ = 2**62  # chunk sequence numbers and weights versions; far beyond any run, and well inside msgpack's int64
# The highest seq a Progress may name: a restarted actor numbers on from it (seq + 1), and must still have
# room for 2^32 chunks before the chunks' own cap, or one forged Progress would end its chunks for good.
MAX_PROGRESS_SEQ = MAX_SEQ - 2**32
MAX_ACTORS = 1024  # actor ids are 0 .. MAX_ACTORS - 1, which bounds per-actor bookkeeping
# The least log-probability an acting policy gives an action it took. An action of probability below
# 1e-8 is sampled about once in 1e8 steps, so refusing such a chunk costs a run nothing, while an
# importance ratio exp(logp - behaviour_logp) stays below 1e8: finite, and clipped. A logp of -100
# (a ratio of e^100, inf in float32) would turn a learner's weights to NaN.
MIN_BEHAVIOUR_LOGP = math.log(1e-8)  # -18.4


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
    max_actors: int = MAX_ACTORS  # actor ids are 0 .. max_actors - 1, which bounds per-actor bookkeeping
    chunk_steps: int | None = None  # when set, every chunk has exactly this many steps (the run's --chunk-steps)
    obs_low: tuple[float, ...] | None = None  # the observation space's bounds, per dimension, when known
    obs_high: tuple[float, ...] | None = None
    max_episode_steps: int | None = None  # the env's time limit: no finished episode is longer

    @property
    def max_bytes(self) -> int:
        """The largest encoding of a valid chunk: every array at its largest, plus room for the map."""
        steps, cells = self.max_steps, self.max_steps * self.max_envs
        floats = (steps + 1) * self.max_envs * self.obs_dim + cells * self.obs_dim + cells * 2  # obs, finals, r, logp
        return 4 * floats + 2 * cells + 12 * cells + 4096  # + terminated, truncated; episode returns, lengths

    @classmethod
    def for_run(cls, run_id: str, obs_dim: int, num_actions: int, chunk_steps: int, envs_per_actor: int,
                obs_low=None, obs_high=None, max_episode_steps: int | None = None):
        """The limits a run's learner applies: every chunk is as long as its own actors make them
        (they take the learner's config), no wider, and holds only what the env can produce."""
        return cls(run_id, obs_dim, num_actions, max_steps=chunk_steps, max_envs=envs_per_actor,
                   chunk_steps=chunk_steps, max_episode_steps=max_episode_steps,
                   obs_low=None if obs_low is None else tuple(float(x) for x in obs_low),
                   obs_high=None if obs_high is None else tuple(float(x) for x in obs_high))


# --- encoding -------------------------------------------------------------

def _pack_array(array: np.ndarray) -> dict:
    array = np.asarray(array, order="C")  # not ascontiguousarray, which makes a 0-d array 1-d
    # msgpack packs a memoryview's bytes as it packs bytes: the array is copied once, into the message
    return {"dtype": array.dtype.str, "shape": list(array.shape), "data": memoryview(array)}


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
    "episode_steps": np.dtype("<i8"),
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
        **({"row": metrics.row} if metrics.row else {}),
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
    seq = _int(m, "seq", 0, MAX_SEQ)
    version = _int(m, "policy_version", 0, MAX_SEQ)
    shape = _field(m, "actions", dict).get("shape")
    if not (isinstance(shape, list) and len(shape) == 2 and all(isinstance(d, int) for d in shape)):
        raise ProtocolError("bad_shape", "actions must be (T, N)")
    steps, envs = shape
    if not (1 <= steps <= limits.max_steps and 1 <= envs <= limits.max_envs):
        raise ProtocolError("too_large", f"chunk of {steps} steps x {envs} envs exceeds "
                                         f"{limits.max_steps} x {limits.max_envs}")
    if limits.chunk_steps is not None and steps != limits.chunk_steps:
        # An on-policy batch stacks chunks side by side, so they must be equally long.
        raise ProtocolError("wrong_length", f"chunk of {steps} steps; this run's chunks have {limits.chunk_steps}")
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
    arrays["episode_steps"] = _array(m.get("episode_steps"), "episode_steps", _CHUNK_ARRAYS["episode_steps"],
                                     (envs,))
    most = limits.max_episode_steps
    if arrays["episode_steps"].size and (arrays["episode_steps"].min() < 0 or
                                         (most is not None and arrays["episode_steps"].max() >= most)):
        raise ProtocolError("bad_episodes", f"episode_steps outside [0, {most})")
    for name in ("observations", "rewards", "final_observations", "episode_returns"):
        _finite(arrays[name], name)
    for name in ("observations", "final_observations"):
        _inside_space(arrays[name], name, limits)
    if not (np.isfinite(arrays["behaviour_logp"]).all() and (arrays["behaviour_logp"] <= 1e-5).all()):
        raise ProtocolError("bad_value", "behaviour_logp must be finite log-probabilities <= 0")
    if arrays["behaviour_logp"].size and arrays["behaviour_logp"].min() < MIN_BEHAVIOUR_LOGP:
        raise ProtocolError("implausible_logp", f"behaviour_logp below {MIN_BEHAVIOUR_LOGP:.1f}, the log of a "
                                                "probability no acting policy samples")
    actions = arrays["actions"]
    if actions.size and (actions.min() < 0 or actions.max() >= limits.num_actions):
        raise ProtocolError("bad_action", f"actions outside [0, {limits.num_actions})")
    if episodes.size and (arrays["episode_lengths"].min() < 1):
        raise ProtocolError("bad_value", "episode_lengths must be >= 1")
    _check_episodes(arrays, limits)
    return TrajectoryChunk(run_id=limits.run_id, actor_id=actor_id, seq=seq, policy_version=version, **arrays)


def _inside_space(obs: np.ndarray, name: str, limits: ChunkLimits) -> None:
    """Observations inside the observation space; float32 rounding of a bound is let through."""
    if limits.obs_low is None or not obs.size:
        return
    low, high = np.asarray(limits.obs_low), np.asarray(limits.obs_high)
    slack = 1e-6 * np.maximum(1.0, np.maximum(np.abs(low), np.abs(high)))
    if (obs < low - slack).any() or (obs > high + slack).any():
        raise ProtocolError("obs_out_of_space", f"{name} outside the observation space")


def _check_episodes(arrays: dict, limits: ChunkLimits) -> None:
    """The finished episodes are those of the done cells, and as long as the chunk says.

    An actor lists an episode for every terminated or truncated cell, in (t, n) row-major order. An
    episode that began inside the chunk (after an earlier done cell of the same env) lasted exactly
    the steps between, and its return is the sum of those rewards; one that began before the chunk
    lasted its episode_steps plus t + 1. None outlasts the env's time limit.
    """
    lengths, returns = arrays["episode_lengths"], arrays["episode_returns"]
    t, n = np.nonzero(arrays["terminated"] | arrays["truncated"])  # row-major: the actor's order
    if len(t) != len(lengths):
        raise ProtocolError("bad_episodes", f"{len(lengths)} finished episodes but {len(t)} done steps")
    if not len(t):
        return
    if limits.max_episode_steps is not None and lengths.max() > limits.max_episode_steps:
        raise ProtocolError("bad_episodes", f"an episode of {lengths.max()} steps; the env's limit is "
                                            f"{limits.max_episode_steps}")
    order = np.lexsort((t, n))  # by env, then by step
    t, n, lengths, returns = t[order], n[order], lengths[order], returns[order]
    began_inside = np.r_[False, n[1:] == n[:-1]]
    start = np.where(began_inside, np.r_[-1, t[:-1]], -1) + 1  # the episode's first step in this chunk
    before = ~began_inside
    carried_over = lengths[before] != arrays["episode_steps"][n[before]] + t[before] + 1
    if carried_over.any() or (lengths[began_inside] != (t - start + 1)[began_inside]).any():
        raise ProtocolError("bad_episodes", "episode_lengths do not match the done steps")
    total, magnitude = _segment_sums(arrays["rewards"], start[began_inside], t[began_inside], n[began_inside])
    # The actor sums the env's rewards before they are rounded to float32, and its sum is rounded too:
    # allow that rounding (2^-24 of each), on rewards that may cancel out.
    if (np.abs(returns[began_inside] - total) > 1e-3 + 1e-6 * (magnitude + np.abs(total))).any():
        raise ProtocolError("bad_episodes", "episode_returns do not match the rewards of their steps")


def _segment_sums(rewards: np.ndarray, start: np.ndarray, end: np.ndarray, env: np.ndarray):
    """Sum and sum of magnitudes of rewards[start..end, env] for each segment, in float64."""
    def cumulative(x):
        return np.concatenate([np.zeros((1, x.shape[1])), np.cumsum(x, axis=0, dtype=np.float64)])
    sums, magnitudes = cumulative(rewards), cumulative(np.abs(rewards))
    return sums[end + 1, env] - sums[start, env], magnitudes[end + 1, env] - magnitudes[start, env]


def decode_weights(payload: bytes, run_id: str, expected_shapes: dict[str, tuple[int, ...]] | None) -> Weights:
    """Weights whose names and shapes equal ``expected_shapes`` (when given) and whose values are finite."""
    m = _unpack(payload, "weights", run_id)
    version = _int(m, "version", 0, MAX_SEQ)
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


def _label(value: Any, name: str, allow_empty: bool = False) -> str:
    """A short printable string: watchers print these, recorders write them into every row."""
    if not isinstance(value, str):
        raise ProtocolError("bad_type", f"{name} is {type(value).__name__}")
    if not (allow_empty or value) or len(value) > MAX_LABEL_CHARS:
        raise ProtocolError("bad_value", f"{name} has {len(value)} characters (1 to {MAX_LABEL_CHARS})")
    if not value.isprintable():  # control characters, terminal escape sequences, bidirectional overrides
        raise ProtocolError("bad_value", f"{name} holds unprintable characters")
    return value


def decode_metrics(payload: bytes, run_id: str | None = None) -> Metrics:
    m = _unpack(payload, "metrics", run_id)
    values = _field(m, "values", dict)
    if len(values) > MAX_METRICS_VALUES:
        raise ProtocolError("too_large", f"{len(values)} metric values > {MAX_METRICS_VALUES}")
    for key, value in values.items():
        _label(key, "a metric name")
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            raise ProtocolError("bad_type", f"metric {key!r} is {type(value).__name__}")
        if not math.isfinite(value):
            raise ProtocolError("not_finite", f"metric {key!r} is {value}")
    timestamp = _field(m, "timestamp", (int, float))
    if isinstance(timestamp, bool) or not math.isfinite(timestamp):
        raise ProtocolError("bad_value", f"timestamp {timestamp!r}")
    row = m.get("row", "")
    if row not in METRICS_ROWS:
        raise ProtocolError("bad_value", f"row {str(row)[:20]!r} is none of {', '.join(METRICS_ROWS[1:])}")
    return Metrics(run_id=_label(m.get("run_id"), "run_id"), role=_label(m.get("role"), "role"),
                   source_id=_label(m.get("source_id"), "source_id"),
                   host=_label(m.get("host"), "host", allow_empty=True), pid=_int(m, "pid"),
                   timestamp=float(timestamp), values={k: float(v) for k, v in values.items()}, row=row)


def decode_progress(payload: bytes, run_id: str) -> Progress:
    m = _unpack(payload, "progress", run_id)
    return Progress(run_id=run_id, version=_int(m, "version", 0, MAX_SEQ), env_steps=_int(m, "env_steps"),
                    consumed=_seq_by_actor(m, "consumed"), received=_seq_by_actor(m, "received"))


def _seq_by_actor(m: dict, name: str) -> dict[int, int]:
    """[actor id, seq] pairs under the chunks' own caps (and seqs at most MAX_PROGRESS_SEQ)."""
    pairs = _field(m, name, list)
    if len(pairs) > MAX_ACTORS:
        raise ProtocolError("too_large", f"{name} lists {len(pairs)} actors > {MAX_ACTORS}")
    seqs = {}
    for pair in pairs:
        if (not isinstance(pair, list) or len(pair) != 2
                or not all(isinstance(x, int) and not isinstance(x, bool) for x in pair)):
            raise ProtocolError("bad_value", f"{name} must be a list of [actor_id, seq] pairs")
        actor, seq = pair
        if not (0 <= actor < MAX_ACTORS and -1 <= seq <= MAX_PROGRESS_SEQ):
            raise ProtocolError("out_of_range", f"{name}: actor {actor} (0 to {MAX_ACTORS - 1}), "
                                                f"seq {seq} (-1 to {MAX_PROGRESS_SEQ})")
        seqs[actor] = seq
    return seqs


MAX_CONFIG_CHARS = 64 * 1024


class ConfigLimits(NamedTuple):
    """The most an actor builds from a RunConfig: it makes its environments, chunk buffers and network
    from whatever arrives on the config key, so a stranger's envs_per_actor of 10^9 must not reach an
    allocation. The config defines the numbers (``algos.config.actor_limits``); the codec applies them."""

    ints: dict[str, int]  # integer settings: the largest value
    chars: dict[str, int]  # string settings: the most characters
    sizes: dict[str, tuple[int, int]]  # comma-separated sizes ("64,64"): the most items, the largest item
    cells: tuple[tuple[str, str], int]  # two settings whose product is allocated, and the largest product


def decode_run_config(payload: bytes, run_id: str, limits: ConfigLimits) -> RunConfig:
    """A run's config, flat, for run ``run_id``, and within ``limits``, what an actor can afford to build."""
    m = _unpack(payload, "config", run_id)
    text = _field(m, "config", str)
    if len(text) > MAX_CONFIG_CHARS:
        raise ProtocolError("too_large", f"config of {len(text)} characters > {MAX_CONFIG_CHARS}")
    try:
        config = json.loads(text)
    except (ValueError, RecursionError) as exc:  # deep nesting ("[" * 1000) recurses in the parser
        raise ProtocolError("malformed", f"config is not JSON ({type(exc).__name__})") from None
    if not isinstance(config, dict) or not all(isinstance(v, (str, int, float, bool)) for v in config.values()):
        raise ProtocolError("bad_value", "config must be a flat JSON object of strings, numbers and booleans")
    if config.get("run_id", run_id) != run_id:
        raise ProtocolError("wrong_run", f"the config is of run {config['run_id']!r}, expected {run_id!r}")
    check_run_config_sizes(config, limits)
    return RunConfig(run_id=run_id, config=config)


def check_run_config_sizes(config: dict, limits: ConfigLimits) -> None:
    """Raise ProtocolError when ``config`` (TrainConfig fields) asks an actor for more than ``limits``
    allow. A learner checks its own config with it before it starts, so that what it publishes is a
    config its actors accept."""
    for name, most in limits.ints.items():
        if name in config:
            value = config[name]
            if not isinstance(value, int) or isinstance(value, bool):
                raise ProtocolError("bad_type", f"config {name} is {type(value).__name__}, not an integer")
            if value > most:
                raise ProtocolError("out_of_range", f"config {name}={value} > {most}")
    (first, second), most_cells = limits.cells
    cells = config.get(first, 1) * config.get(second, 1)
    if cells > most_cells:
        raise ProtocolError("out_of_range", f"config {first} x {second} = {cells} > {most_cells}")
    for name, most in limits.chars.items():
        if name in config and not (isinstance(config[name], str) and len(config[name]) <= most):
            raise ProtocolError("bad_type", f"config {name} must be a string of at most {most} characters")
    for name, (most_items, largest) in limits.sizes.items():
        sizes = [s.strip() for s in config.get(name, "").split(",") if s.strip()]
        if len(sizes) > most_items or any(s.isdigit() and int(s) > largest for s in sizes):
            raise ProtocolError("out_of_range", f"config {name}={config[name]!r}: at most {most_items} "
                                                f"sizes of at most {largest}")


def decode_stop(payload: bytes, run_id: str) -> Stop:
    m = _unpack(payload, "stop", run_id)
    return Stop(run_id=run_id, reason=_field(m, "reason", str))
