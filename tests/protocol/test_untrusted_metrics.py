"""Metrics from a stranger: labels short and printable, values finite and within what the run can produce,
each row of its own kind. What is not is refused and counted where it enters a process (a watcher, a
record, a callback, TensorBoard), and no sink but the user's callback ends the run."""
from __future__ import annotations

import csv
import threading
import time

import msgpack
import pytest

from tests.helpers import EVENT_S, free_endpoint, small_config, until
from tests.protocol.test_untrusted_chunks import RUN
from zenrl.algos import get_algorithm
from zenrl.launch.watch import live_line
from zenrl.learner.learner import LearnerLoop
from zenrl.protocol import (
    SCHEMA_VERSION,
    Metrics,
    ProtocolError,
    check_run_id,
    decode_metrics,
    encode_metrics,
    keys_for,
)
from zenrl.protocol.session import open_session, reliable_publisher


def stranger_metrics(role: str, values: dict, row: str = "") -> bytes:
    return encode_metrics(Metrics(RUN, role, "0", "stranger", 1, time.time(), values, *([row] if row else [])))


def metrics_payload(**fields) -> bytes:
    message = {"schema": SCHEMA_VERSION, "kind": "metrics", "run_id": RUN, "role": "actor", "source_id": "0",
               "host": "h", "pid": 1, "timestamp": 0.0, "values": {"x": 1.0}}
    return msgpack.packb({**message, **fields})


@pytest.mark.parametrize("fields, reason", [
    ({"host": "h" * 100_000}, "bad_value"),
    ({"role": "\x1b[2J\x1b[31mlearner"}, "bad_value"),
    ({"host": "evil\u202e"}, "bad_value"),  # a bidirectional override
    ({"source_id": "0\n1"}, "bad_value"),
    ({"values": {"x" * 1000: 1.0}}, "bad_value"),
    ({"values": {"x": float("nan")}}, "not_finite"),
    ({"values": {"x": float("inf")}}, "not_finite"),
    ({"timestamp": float("nan")}, "bad_value"),
])
def test_metrics_labels_are_short_and_printable_and_values_finite(fields, reason):
    with pytest.raises(ProtocolError) as caught:
        decode_metrics(metrics_payload(**fields), RUN)
    assert caught.value.reason == reason


def test_the_learners_own_metrics_decode(tmp_path, session):
    cfg = small_config(tmp_path)
    learner = LearnerLoop(cfg, get_algorithm("ppo"), session, tmp_path)
    learner.stats.last_update_metrics = {"loss_policy": float("nan")}  # as when every gradient step was skipped
    values = decode_metrics(encode_metrics(Metrics(cfg.run_id, "learner", "0", "host", 1, 0.0,
                                                   learner.live_values()))).values
    assert "loss_policy" not in values and values["skipped_updates"] == 0


def test_watch_prints_no_escape_sequences_and_run_ids_refuse_a_trailing_newline():
    line = live_line(Metrics(RUN, "actor", "0\x1b]0;pwned\x07", "\x1b[2Jhost", 1, 0.0, {"episodes": 3.0}))
    assert "\x1b" not in line and "\x07" not in line and "episodes 3" in line
    assert "\x1b" not in live_line(Metrics(RUN, "\x1b[31mlearner", "0", "h", 1, 0.0, {"\x1b[1mloss_x": 1.0}))
    with pytest.raises(ValueError):
        check_run_id("run\n")
    assert check_run_id("run") == "run"


def _metrics_payload(role: str, source_id: str, values: dict) -> bytes:
    return encode_metrics(Metrics(RUN, role, source_id, "host", 1, time.time(), values))


def test_a_metrics_message_on_another_roles_key_is_refused_by_watchers(session, capsys):
    from zenrl.launch.watch import metrics_messages
    keys = keys_for(RUN)
    forged = reliable_publisher(session, keys.metrics("actor", "7"))
    genuine = reliable_publisher(session, keys.metrics("learner", "0"))
    done = threading.Event()

    def publish():
        while not done.is_set():  # until the watcher has read five
            forged.put(_metrics_payload("learner", "0", {"env_steps": 999_999_999}))
            genuine.put(_metrics_payload("learner", "0", {"env_steps": 100}))
            time.sleep(0.02)

    thread = threading.Thread(target=publish)
    thread.start()
    received = []
    try:
        for message in metrics_messages(session, RUN, duration_s=EVENT_S):
            received.append(message)
            if len(received) == 5:
                break
    finally:
        done.set()
        thread.join()
    assert received and {m.values["env_steps"] for m in received} == {100}
    assert capsys.readouterr().err.count("wrong_key") == 1  # said once, not once per message


def test_record_writes_no_cell_a_spreadsheet_would_run_as_a_formula(tmp_path):
    from zenrl.launch.watch import record
    endpoint = free_endpoint()
    out = tmp_path / "record.csv"
    with open_session(listen=[endpoint]) as session:
        publisher = reliable_publisher(session, keys_for(RUN).metrics("actor", "0"))
        thread = threading.Thread(target=record, args=(endpoint, RUN, out, 2.0))
        thread.start()
        while thread.is_alive():
            publisher.put(_metrics_payload("actor", "0", {'=HYPERLINK("http://x")': 1.0, "+1": -2.0, "ok": -3.0}))
            time.sleep(0.05)
    rows = list(csv.DictReader(out.open()))
    assert rows and {r["name"] for r in rows} == {'\'=HYPERLINK("http://x")', "'+1", "ok"}
    assert {float(r["value"]) for r in rows} == {1.0, -2.0, -3.0}  # numbers stay numbers, minus signs and all


def test_metrics_beyond_what_the_run_can_produce_are_refused_and_counted_and_end_no_sink(tmp_path, session,
                                                                                          capsys):
    from zenrl.launch.signals import StopRequested
    from zenrl.launch.sinks import MetricsFeed, Sink
    from zenrl.launch.tensorboard import TensorBoardSink
    from zenrl.protocol.metrics_limits import metrics_limits
    from zenrl.protocol.session import metrics_publisher

    class Kept(Sink):
        def __init__(self):
            self.records = []

        def record(self, record):
            self.records.append(record)

    class Breaks(Sink):
        name = "a sink that breaks"

        def record(self, record):
            raise ValueError("broken")

    cfg = small_config(tmp_path, steps=10_000)  # chunks of 4 x 8 steps: env steps end below 2 x (10,000 + 32)
    kept, board = Kept(), tmp_path / "board"
    feed = MetricsFeed([kept, Breaks(), TensorBoardSink(board)], limits=metrics_limits(cfg.to_dict()))
    feed.attach(session, RUN)
    learner, actor = (metrics_publisher(session, keys_for(RUN).metrics(role, "0")) for role in ("learner", "actor"))
    beyond = [{"env_steps": 1e300}, {"env_steps": 20_065}, {"env_steps": -1}, {"env_steps": 10.5},
              {"episodes": 1e18}, {"updates": 2.0**60}, {"actors_alive": 5000}, {"steps_per_s": 1e300},
              {"wall_s": -3}, {"loss_policy": 1e39}]
    actor.put(stranger_metrics("actor", {"env_steps": 64, "episode_return": -500}, row="episode"))  # the learner's only
    for values in beyond:
        learner.put(stranger_metrics("learner", values))
    learner.put(stranger_metrics("learner", {"env_steps": 20_064, "loss_policy": 3e38}))  # the bounds themselves
    learner.put(stranger_metrics("learner", {"env_steps": 512, "episode_return": -500}, row="episode"))
    stop = StopRequested()
    try:
        assert until(lambda: len(kept.records) == 2 and sum(feed.reader.refused.values()) == len(beyond) + 1,
                     between=lambda: feed.poll(stop)), \
            f"got {len(kept.records)} records and {dict(feed.reader.refused)} refused"
        assert not stop  # the sink that raised on both records ended nothing
        feed.close({"env_steps": 512})
    finally:
        stop.restore()
    assert feed.reader.refused == {"out_of_range": len(beyond), "bad_value": 1}
    assert feed.sink_errors == {"a sink that breaks": 2} and feed.error is None
    assert [(r.kind, r.env_steps) for r in kept.records] == [("live", 20_064), ("episode", 512)]
    err = capsys.readouterr().err
    assert err.count("a sink that breaks failed on a metrics record") == 1  # said once; then counted
    assert "refused 11 metrics message(s) the run cannot have sent (bad_value 1, out_of_range 10)" in err
    events = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator").EventAccumulator(str(board))
    events.Reload()
    assert [e.step for e in events.Scalars("learner/env_steps")] == [20_064]
    assert [e.step for e in events.Scalars("episode/episode_return")] == [512]


def test_a_metrics_row_says_its_kind_and_no_other_kind_decodes():
    row = decode_metrics(stranger_metrics("learner", {"env_steps": 64, "loss_policy": 0.5}, row="update"), RUN)
    assert row.row == "update" and row.values == {"env_steps": 64.0, "loss_policy": 0.5}
    assert decode_metrics(stranger_metrics("learner", {"env_steps": 64}), RUN).row == ""  # live metrics
    message = msgpack.unpackb(stranger_metrics("learner", {"env_steps": 64}, row="eval"))
    for bogus in ("live", "Episode", 3, ["update"], None):
        with pytest.raises(ProtocolError) as caught:
            decode_metrics(msgpack.packb({**message, "row": bogus}), RUN)
        assert caught.value.reason == "bad_value"


def test_an_actors_first_report_before_it_holds_weights_is_within_the_runs_bounds(tmp_path):
    """An actor reports as soon as it starts, with policy_version -1 until its first weights: the bounds
    where metrics enter take it (a notebook's bar once refused it and said so in the cell's last line)."""
    from zenrl.actors.actor import ActorMetrics
    from zenrl.actors.link import LinkCounts
    from zenrl.protocol.metrics_limits import check_metrics, metrics_limits

    class Keep:
        def put(self, payload):
            self.payload = payload
    publisher = Keep()
    ActorMetrics(publisher, RUN, 0).maybe_put(-1, LinkCounts())
    message = decode_metrics(publisher.payload, RUN)
    assert message.values["policy_version"] == -1
    assert check_metrics(message, metrics_limits(small_config(tmp_path).to_dict())) is message
    with pytest.raises(ProtocolError, match="policy_version"):
        check_metrics(message._replace(values={**message.values, "policy_version": -2.0}), metrics_limits(None))
