"""A stranger's metrics where they enter the process that started a run (launch/sinks.py, metrics_gate.py):
a flood never keeps a poll from returning, learner-role messages come only from the run's learner, and
new sources and names cannot grow what the sinks write."""
from __future__ import annotations

import csv
import itertools
import threading
import time

import pytest

from tests.helpers import EVENT_S, FakeClock, free_endpoint, small_config, until
from tests.protocol.test_untrusted_chunks import RUN
from tests.protocol.test_untrusted_metrics import stranger_metrics
from zenrl.protocol import Metrics, encode_metrics, keys_for
from zenrl.protocol.session import metrics_publisher, open_client, open_session


class Kept:
    """A sink that keeps its records; with ``delay_s``, a sink slower than a flood."""
    name, may_stop = "kept", False

    def __init__(self, delay_s: float = 0.0):
        self.records, self.delay_s = [], delay_s

    def record(self, record):
        self.records.append(record)
        time.sleep(self.delay_s)

    def close(self, summary):
        pass


def from_actor(actor_id: int, values: dict) -> bytes:
    return encode_metrics(Metrics(RUN, "actor", str(actor_id), "stranger", 1, time.time(), values))


def test_a_flood_of_metrics_never_keeps_a_poll_from_returning_and_a_stop_ends_the_polling():
    from zenrl.launch.signals import StopRequested
    from zenrl.launch.sinks import POLL_MAX_MESSAGES, MetricsFeed
    endpoint, done, sent = free_endpoint(), threading.Event(), [0]
    slow = Kept(delay_s=0.002)  # a sink slower than the flood
    with open_session(listen=[endpoint]) as hub, open_client([endpoint], wait_s=EVENT_S) as stranger:
        feed = MetricsFeed([slow])
        feed.attach(hub, RUN)
        publisher = metrics_publisher(stranger, keys_for(RUN).metrics("actor", "3"))

        def flood():
            deadline = time.monotonic() + EVENT_S  # until the test is done with it
            while not done.is_set() and time.monotonic() < deadline:
                publisher.put(from_actor(3, {"env_steps": 64}))
                sent[0] += 1

        thread = threading.Thread(target=flood, daemon=True)
        thread.start()
        stop = StopRequested()
        try:
            assert until(lambda: sent[0] > 4 * POLL_MAX_MESSAGES), "the flood never began"
            for _ in range(5):  # each poll returns after its share, however much waits
                before = len(slow.records)
                feed.poll(stop)
                assert len(slow.records) - before <= POLL_MAX_MESSAGES
            stop.signals.append("SIGINT")
            before = len(slow.records)
            feed.poll(stop)  # a stop set: the poll takes nothing, so the caller's loop goes on to it
            assert len(slow.records) == before
            assert until(lambda: feed.reader.dropped > 0, between=lambda: feed.poll(None, 1)), \
                "the flood never overflowed the reader's queue"
        finally:
            done.set()
            thread.join()
            stop.restore()
            feed.close()


def test_learner_messages_from_another_process_than_the_runs_learner_are_refused_and_counted(session, capsys):
    from zenrl.launch.signals import StopRequested
    from zenrl.launch.sinks import MetricsFeed
    kept = Kept()
    feed = MetricsFeed([kept])
    feed.expect_learner(4242, "learner-host")
    feed.attach(session, RUN)
    learner = metrics_publisher(session, keys_for(RUN).metrics("learner", "0"))
    forged = {"env_steps": 0, "eval_mean": 0.0}
    learner.put(stranger_metrics("learner", forged, row="eval"))  # host "stranger", pid 1
    for pid, host in ((4242, "another-host"), (4243, "learner-host"), (4242, "learner-host")):
        learner.put(encode_metrics(Metrics(RUN, "learner", "0", host, pid, time.time(),
                                           {"env_steps": 64, "eval_mean": -500.0}, "eval")))
    stop = StopRequested()
    try:
        assert until(lambda: kept.records and feed.reader.refused["not_the_runs_learner"] == 3,
                     between=lambda: feed.poll(stop)), f"got {kept.records} and {dict(feed.reader.refused)}"
    finally:
        stop.restore()
        feed.close()
    assert [(r.host, r.pid, r.values["eval_mean"]) for r in kept.records] == [("learner-host", 4242, -500.0)]
    err = capsys.readouterr().err
    assert err.count("not_the_runs_learner") == 2  # said once as it came, once in the closing count
    assert "not_the_runs_learner 3" in err


def test_a_flood_of_new_sources_and_names_leaves_what_the_sinks_write_bounded(tmp_path, session):
    from zenrl.launch.metrics_gate import MAX_NAMES_PER_SOURCE
    from zenrl.launch.sinks import MetricsFeed
    from zenrl.launch.tensorboard import TensorBoardSink
    from zenrl.launch.watch import CsvRecord
    from zenrl.protocol.codec import MAX_ACTORS
    from zenrl.protocol.metrics_limits import metrics_limits
    board, out, kept = tmp_path / "board", tmp_path / "record.csv", Kept()
    feed = MetricsFeed([TensorBoardSink(board), CsvRecord(out, RUN), kept],
                       limits=metrics_limits(small_config(tmp_path / "run").to_dict()))
    feed.attach(session, RUN)
    feed.gate.clock = itertools.count(step=60).__next__  # a minute between messages: no source sends too often
    keys = keys_for(RUN)
    sources, new_names = 2 * MAX_ACTORS, 3 * MAX_NAMES_PER_SOURCE
    for actor_id in range(sources):  # one name from each: ids from MAX_ACTORS up name no actor
        session.put(keys.metrics("actor", str(actor_id)), from_actor(actor_id, {"n": 1.0}))
    for i in range(new_names):  # actor 5, a new name in each message
        session.put(keys.metrics("actor", "5"), from_actor(5, {f"v{i}": 1.0}))
    # Last on actor 5's key, so it arrives after its others: each source's queue is taken in turn and in order
    session.put(keys.metrics("actor", "5"), from_actor(5, {"n": 2.0}))
    last = lambda: any(r.source_id == "5" and r.values == {"n": 2.0} for r in kept.records)  # noqa: E731
    try:
        assert until(last, between=feed.poll), f"the last message never came ({len(kept.records)} records)"
    finally:
        feed.close()
    assert feed.reader.refused == {"not_a_source": sources - MAX_ACTORS,
                                   "too_many_names": new_names - (MAX_NAMES_PER_SOURCE - 1)}
    rows = list(csv.DictReader(out.open()))
    assert len({(row["source_id"], row["name"]) for row in rows}) == MAX_ACTORS + MAX_NAMES_PER_SOURCE - 1
    accumulator = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")
    events = accumulator.EventAccumulator(str(board), size_guidance={accumulator.SCALARS: 0})
    events.Reload()
    tags = events.Tags()["scalars"]
    assert len(tags) == MAX_ACTORS + MAX_NAMES_PER_SOURCE - 1
    assert f"actor/{MAX_ACTORS - 1}/n" in tags and f"actor/{MAX_ACTORS}/n" not in tags


def test_a_flood_of_live_metrics_from_one_source_writes_a_bounded_number_of_them(tmp_path, session):
    from zenrl.launch.metrics_gate import LIVE_BURST, LIVE_PER_S
    from zenrl.launch.sinks import MetricsFeed
    from zenrl.launch.watch import CsvRecord
    out, kept, clock = tmp_path / "record.csv", Kept(), FakeClock()
    feed = MetricsFeed([CsvRecord(out, RUN), kept])
    feed.attach(session, RUN)
    feed.gate.clock = clock
    key = keys_for(RUN).metrics("actor", "3")

    def flood(count: int) -> None:
        taken = feed.reader.taken
        for _ in range(count):
            session.put(key, from_actor(3, {"env_steps": 64, "episodes": 1}))
        assert until(lambda: feed.reader.taken == taken + count, between=feed.poll), \
            f"took {feed.reader.taken - taken} of {count}"

    try:
        flood(100)  # at one instant: the burst passes
        assert len(kept.records) == LIVE_BURST and feed.reader.refused == {"too_often": 100 - LIVE_BURST}
        clock.advance(1.0)
        flood(100)  # a second later: what a second refills
        assert len(kept.records) == LIVE_BURST + LIVE_PER_S
    finally:
        feed.close()
    assert len(list(csv.DictReader(out.open()))) == 2 * (LIVE_BURST + LIVE_PER_S)  # two values a message
