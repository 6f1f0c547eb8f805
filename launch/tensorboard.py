"""``--tensorboard DIR``: the run's metrics as TensorBoard scalars, from the records of its metrics feed
(sinks.py), in ``zenrl train``, ``zenrl learner`` and ``zenrl record``.

    writer = tensorboard_sink(cfg)           # into DIR/<the run directory's name>; None without the flag
    feed = MetricsFeed([writer])             # every record: metrics.csv's rows and the live metrics

Each metrics.csv row becomes scalars ``<kind>/<column>`` (``episode/episode_return``,
``update/loss_policy``, ``eval/eval_mean``) at the row's env steps, one point per row, so TensorBoard
draws the curves ``zenrl plot`` draws; the live metrics (about once a second) become ``learner/<name>``
(the throughput, the actors, the rejections) and ``actor/<id>/<name>``.
"""
from __future__ import annotations

import importlib.util
import json
import os
import time
from pathlib import Path

from zenrl.algos import ConfigError, TrainConfig

from .sinks import MetricsRecord, Sink

TENSORBOARD_MISSING = "--tensorboard needs the tensorboard package: pip install 'zenrl[tensorboard]'"
# A row's own bookkeeping, which TensorBoard has as the point's step and wall time, or gets from the live metrics
ROW_BOOKKEEPING = frozenset({"env_steps", "wall_s", "updates", "weights_version"})


def require_tensorboard(directory: str) -> None:
    """ConfigError, before any run file is touched, when TensorBoard files cannot be written into
    ``directory``: the package is missing (the message names the extra), or the directory cannot be made."""
    if importlib.util.find_spec("tensorboard") is None:
        raise ConfigError(TENSORBOARD_MISSING)
    path = Path(directory)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--tensorboard {directory}: cannot make it ({exc.strerror or exc})") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise ConfigError(f"--tensorboard {directory}: not writable")


class TensorBoardSink(Sink):
    """Every metric as a TensorBoard scalar, against the record's env steps, at the time it was published:
    ``<kind>/<column>`` for a metrics.csv row, ``learner/<name>`` and ``actor/<id>/<name>`` for the live
    metrics. The run's config is the text ``config``, and its
    summary, at the end, the text ``summary``. Events go to disk within a second (the writer's own
    thread), so TensorBoard shows a run as it trains. Writes with tensorboard's own event writer: the
    process needs neither torch nor TensorFlow."""
    name = "the TensorBoard writer"
    FLUSH_S = 1.0

    def __init__(self, logdir: Path, config: dict | None = None):
        try:
            from tensorboard.compat.proto.event_pb2 import Event
            from tensorboard.compat.proto.summary_pb2 import Summary
            from tensorboard.summary.writer.event_file_writer import EventFileWriter
        except ImportError as exc:
            raise ConfigError(f"{TENSORBOARD_MISSING} ({exc})") from None
        self.Event, self.Summary = Event, Summary
        self.logdir = Path(logdir)
        self.writer = EventFileWriter(str(self.logdir), max_queue_size=1000, flush_secs=self.FLUSH_S)
        self.scalars = 0
        self.has_config = False
        if config is not None:
            self.add_config(config)

    def add_config(self, config: dict) -> None:
        if not self.has_config:
            self.add_text("config", config)
            self.has_config = True

    def add_text(self, tag: str, values: dict, step: int = 0) -> None:
        """``values`` as JSON, in a Markdown code block, under ``tag`` (TensorBoard's Text tab)."""
        from tensorboard.compat.proto.summary_pb2 import SummaryMetadata
        from tensorboard.compat.proto.tensor_pb2 import TensorProto
        from tensorboard.compat.proto.tensor_shape_pb2 import TensorShapeProto
        from tensorboard.plugins.text.plugin_data_pb2 import TextPluginData
        text = "\n".join("    " + line for line in json.dumps(values, indent=2, sort_keys=True).splitlines())
        metadata = SummaryMetadata(plugin_data=SummaryMetadata.PluginData(
            plugin_name="text", content=TextPluginData(version=0).SerializeToString()))
        tensor = TensorProto(dtype="DT_STRING", string_val=[text.encode()],
                             tensor_shape=TensorShapeProto(dim=[TensorShapeProto.Dim(size=1)]))
        self._add([self.Summary.Value(tag=tag, metadata=metadata, tensor=tensor)], step, time.time())

    def record(self, record: MetricsRecord) -> None:
        if record.kind != "live":  # a metrics.csv row: one point per column
            values = {f"{record.kind}/{name}": value for name, value in record.values.items()
                      if name not in ROW_BOOKKEEPING}
        else:
            prefix = "learner" if record.role == "learner" else f"{record.role}/{record.source_id}"
            values = {f"{prefix}/{name}": value for name, value in record.values.items()}
        self._add([self.Summary.Value(tag=tag, simple_value=float(value)) for tag, value in sorted(values.items())],
                  record.env_steps, record.timestamp)
        self.scalars += len(values)

    def _add(self, values: list, step: int, wall_time: float) -> None:
        self.writer.add_event(self.Event(wall_time=wall_time, step=int(step), summary=self.Summary(value=values)))

    def close(self, summary: dict | None) -> None:
        if summary is not None:
            self.add_text("summary", summary, step=int(summary.get("env_steps") or 0))
        self.writer.close()


def tensorboard_sink(cfg: TrainConfig) -> TensorBoardSink | None:
    """The run's TensorBoard writer, into ``--tensorboard DIR``/<the run directory's name> (so several
    runs in one DIR compare side by side), or None without the flag."""
    if not cfg.tensorboard:
        return None
    return TensorBoardSink(Path(cfg.tensorboard) / Path(cfg.run_dir).resolve().name, cfg.to_dict())
