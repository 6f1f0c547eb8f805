"""A stranger's metrics during a real training: they end neither a --tensorboard run nor its record, and
evaluation rows on the learner's key reach no callback of a processes-mode run."""
from __future__ import annotations

import json
import threading
import time

import pytest

from tests.helpers import EVENT_S, training_and_its_record
from tests.protocol.test_untrusted_chunks import RUN
from tests.protocol.test_untrusted_metrics import stranger_metrics
from zenrl.protocol import keys_for
from zenrl.protocol.session import metrics_publisher, open_client


@pytest.mark.slow
def test_a_strangers_metrics_end_neither_a_tensorboard_run_nor_its_record(tmp_path):
    import signal

    from zenrl.protocol.session import metrics_publisher, open_client
    run_dir, board, recorded = tmp_path / "run", tmp_path / "board", tmp_path / "recorded"
    flags = ["--algo", "ppo", "--steps", "60000", "--run-id", RUN, "--envs-per-actor", "8", "--eval-episodes", "1",
             "--progress-every", "0", "--tensorboard", str(board)]
    with training_and_its_record(run_dir, recorded, flags) as (training, record):
        endpoint = (run_dir / "endpoint.txt").read_text().strip()
        with open_client([endpoint], wait_s=30) as stranger:
            learner_key = metrics_publisher(stranger, keys_for(RUN).metrics("learner", "0"))
            while training.poll() is None:  # the learner's key, the learner's role: only the values give it away
                learner_key.put(stranger_metrics("learner", {"env_steps": 1e300, "steps_per_s": 1e300}))
                time.sleep(0.05)
        _, err = training.communicate(timeout=240)
        record.send_signal(signal.SIGINT)
        _, record_err = record.communicate(timeout=60)
    assert training.returncode == 0, err
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["stopped_by"] is None and summary["env_steps"] >= 60_000
    for said in (err, record_err):  # refused where the metrics enter, counted, and said in one line each
        assert "ignoring a bad metrics message (out_of_range: env_steps 1e+300" in said and "Traceback" not in said
        assert "metrics message(s) the run cannot have sent (out_of_range " in said
    accumulator = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")
    for logdir in (board / "run", recorded / "run"):
        events = accumulator.EventAccumulator(str(logdir))
        events.Reload()
        assert max(e.step for e in events.Scalars("learner/env_steps")) == summary["env_steps"]


@pytest.mark.slow
def test_a_strangers_eval_rows_on_the_learners_key_reach_no_callback_of_a_processes_run(tmp_path):
    """The reviewer's attack: a callback that stops on eval_mean >= -100 was tripped at env step 0 by a
    stranger's eval rows on metrics/learner/0."""
    import zenrl
    run_dir, done, seen = tmp_path / "run", threading.Event(), []

    def stranger():
        deadline = time.monotonic() + 240
        while not (run_dir / "endpoint.txt").exists() and time.monotonic() < deadline and not done.is_set():
            time.sleep(0.05)
        endpoint = (run_dir / "endpoint.txt").read_text().strip()
        with open_client([endpoint], wait_s=EVENT_S) as client:
            publisher = metrics_publisher(client, keys_for(RUN).metrics("learner", "0"))
            while not done.is_set() and time.monotonic() < deadline:
                publisher.put(stranger_metrics("learner", {"env_steps": 0, "eval_mean": 0.0}, row="eval"))
                time.sleep(0.01)

    def callback(record):
        seen.append(record)
        return not (record.kind == "eval" and record.values["eval_mean"] >= -100)

    thread = threading.Thread(target=stranger, daemon=True)
    thread.start()
    try:
        run = zenrl.train(algo="ppo", steps=8192, run_id=RUN, run_dir=str(run_dir), callback=callback,
                          eval_episodes=1, progress_every=0, quiet=True)
    finally:
        done.set()
        thread.join()
    assert run.summary["stopped_by"] is None and run.summary["env_steps"] >= 8192
    learners = {(r.host, r.pid) for r in seen if r.role == "learner"}
    assert learners and ("stranger", 1) not in learners, learners
    assert json.loads((run_dir / "summary.json").read_text())["stopped_by"] is None
