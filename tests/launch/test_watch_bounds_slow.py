"""``zenrl watch`` shows the run's learner and its actors (ids below 1024), a screenful at most, however
many sources a stranger publishes as, and counts what it refused."""
from __future__ import annotations

import subprocess
import sys
import threading
import time

import pytest

from tests.helpers import EVENT_S, free_endpoint
from tests.launch.test_watch_bounds import RUN, metrics
from zenrl.launch.watch_view import LINE_EVERY_S
from zenrl.protocol import encode_metrics, keys_for
from zenrl.protocol.session import open_hub, open_session


@pytest.mark.slow
def test_watch_of_a_run_flooded_by_3000_actor_ids_prints_a_bounded_output_with_the_learners_line(tmp_path):
    endpoint = free_endpoint()
    keys = keys_for(RUN)
    with open_hub([endpoint]), open_session(connect=[endpoint]) as stranger:
        publishers = {}

        def publish(stop: threading.Event) -> None:
            while not stop.is_set():
                for source in [("learner", "0"), *(("actor", str(i)) for i in range(3000))]:
                    key = keys.metrics(*source)
                    publisher = publishers.get(key) or publishers.setdefault(key, stranger.declare_publisher(key))
                    publisher.put(encode_metrics(metrics(*source)))
                time.sleep(0.1)
        stop = threading.Event()
        thread = threading.Thread(target=publish, args=(stop,), daemon=True)
        thread.start()
        try:
            done = subprocess.run([sys.executable, "-m", "zenrl", "watch", RUN, "--connect", endpoint, "--duration",
                                   "5"], capture_output=True, text=True, timeout=EVENT_S, stdin=subprocess.DEVNULL)
        finally:
            stop.set()
            thread.join(timeout=EVENT_S)
    lines = done.stdout.splitlines()
    assert done.returncode == 0, done.stderr[-2000:]
    assert any(line.startswith("learner 0@host") for line in lines)
    # one line per source at most every LINE_EVERY_S: 1,025 sources for 5 s
    assert 0 < len(lines) <= 1025 * (5 / LINE_EVERY_S + 1), len(lines)
    assert not any(line.split()[1].split("@")[0] in {"1024", "2999"} for line in lines)
    assert "refused" in done.stderr and "bad_actor_id" in done.stderr
