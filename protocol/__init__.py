"""Messages, their msgpack encoding and validation, and the Zenoh key space."""
from .codec import (
                    ChunkLimits,
                    ConfigLimits,
                    ProtocolError,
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
from .keys import RunKeys, check_run_id, keys_for
from .messages import SCHEMA_VERSION, Metrics, Progress, RunConfig, Stop, TrajectoryChunk, Weights

__all__ = [
    "SCHEMA_VERSION", "ChunkLimits", "ConfigLimits", "Metrics", "ProtocolError", "Progress", "RunConfig", "RunKeys",
    "Stop",
    "TrajectoryChunk", "Weights", "check_run_id", "decode_chunk", "decode_metrics", "decode_progress",
    "decode_run_config", "decode_stop", "decode_weights", "encode_chunk", "encode_metrics", "encode_progress",
    "encode_run_config", "encode_stop", "encode_weights", "keys_for",
]
