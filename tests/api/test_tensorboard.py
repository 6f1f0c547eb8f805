"""``--tensorboard DIR``: every learner and actor metric as a TensorBoard scalar against env steps, live,
with the run's config as text, from ``zenrl train`` (and ``zenrl.train``) and from ``zenrl record`` of
a run already going; read back here with TensorBoard's own reader. Without the tensorboard package the
flag is refused in one line that names the extra, before any file is written."""
from __future__ import annotations

import importlib.util
import json
import os
import socket
import threading
import time

import pandas as pd
import pytest

import zenrl
from tests.helpers import TINY_FLAGS, free_endpoint, metrics_every, sessions_opened
from zenrl.algos import get_algorithm
from zenrl.cli.commands import main
from zenrl.protocol import Metrics, RunConfig, encode_metrics, encode_run_config, keys_for
from zenrl.protocol.session import metrics_publisher, open_hub, reliable_publisher

event_accumulator = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")


def read_events(logdir) -> event_accumulator.EventAccumulator:
    events = event_accumulator.EventAccumulator(str(logdir), size_guidance={"scalars": 0, "tensors": 0})
    events.Reload()
    return events


def text(events, tag: str) -> str:
    return events.Tensors(tag)[0].tensor_proto.string_val[0].decode()


# The metrics.csv columns that become TensorBoard's <kind>/<column> scalars, one point per row
ROW_SCALARS = (("episode", "episode_return"), ("episode", "episode_length"), ("update", "loss_policy"),
               ("update", "entropy"), ("eval", "eval_mean"), ("eval", "eval_std"))


def assert_every_row_is_a_point(events, metrics: pd.DataFrame, after_step: int = -1) -> None:
    """Each metrics.csv row (of those past ``after_step``) is one point of its kind's scalars, at its env
    steps, with its value."""
    for kind, column in ROW_SCALARS:
        rows = metrics[(metrics.kind == kind) & (metrics.env_steps > after_step)]
        points = [event for event in events.Scalars(f"{kind}/{column}") if event.step > after_step]
        assert len(rows) and len(points) == len(rows), f"{kind}/{column}: {len(points)} points, {len(rows)} rows"
        assert [event.step for event in points] == rows.env_steps.tolist()
        assert [event.value for event in points] == pytest.approx(rows[column].tolist(), rel=1e-6)


def test_train_writes_every_metric_against_env_steps_as_metrics_csv_has_it(tmp_path, monkeypatch):
    metrics_every(monkeypatch, 0.05)
    run_dir, board = tmp_path / "ppo-run", tmp_path / "board"
    # 8 environments: episodes (of 500 steps at first) end within the budget
    assert main(["train", "--algo", "ppo", *TINY_FLAGS, "--steps", "8192", "--envs-per-actor", "8", "--run-dir",
                 str(run_dir), "--tensorboard", str(board), "--eval-every", "2048", "--eval-every-episodes",
                 "1"]) == 0
    events = read_events(board / "ppo-run")  # DIR/<the run directory's name>
    assert_every_row_is_a_point(events, pd.read_csv(run_dir / "metrics.csv"))
    scalars = set(events.Tags()["scalars"])
    assert {"learner/env_steps", "learner/episodes", "learner/updates", "learner/recent_return", "learner/loss_policy",
            "learner/loss_value", "learner/entropy", "learner/actors_alive", "actor/0/env_steps",
            "actor/0/steps_per_s", "actor/0/policy_version"} <= scalars

    metrics = pd.read_csv(run_dir / "metrics.csv")
    episodes, updates = metrics[metrics.kind == "episode"], metrics[metrics.kind == "update"]
    steps = events.Scalars("learner/env_steps")
    assert len(steps) >= 5 and all(event.step == event.value for event in steps)
    summary = json.loads((run_dir / "summary.json").read_text())
    assert steps[-1].step == summary["env_steps"]  # to the end of the run, not to its last full second
    assert events.Scalars("learner/episodes")[-1].value == len(episodes)
    assert [event.step for event in steps] == sorted(event.step for event in steps)
    assert len(episodes) and events.Scalars("learner/episodes")[-1].value > 0
    for event in events.Scalars("learner/episodes"):  # the episodes metrics.csv has up to that step
        assert event.value == (episodes.env_steps <= event.step).sum()
    for event in events.Scalars("learner/updates"):
        assert event.value == (updates.env_steps <= event.step).sum()
    losses = events.Scalars("learner/loss_policy")
    assert losses
    for event in losses:  # the latest update's loss at that step
        assert event.value == pytest.approx(updates[updates.env_steps <= event.step].loss_policy.iloc[-1], rel=1e-5)
    learner_steps = {event.step for event in steps}
    for event in events.Scalars("actor/0/env_steps"):  # at the learner's env steps (before its first, its own)
        assert event.step in learner_steps or event.step == event.value

    config = text(events, "config")
    assert '"algo": "ppo"' in config and f'"tensorboard": "{board}"' in config
    assert '"stopped_by": null' in text(events, "summary")


def test_without_the_package_the_flag_is_refused_in_one_line_before_any_file(tmp_path, monkeypatch, capsys):
    find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *args: None if name == "tensorboard" else find_spec(name, *args))
    run_dir, board = tmp_path / "run", tmp_path / "board"
    opened = sessions_opened(monkeypatch)
    for command in (["train", *TINY_FLAGS, "--run-dir", str(run_dir), "--tensorboard", str(board)],
                    ["train", "--run-dir", str(run_dir), "--tensorboard", str(board)],  # processes mode
                    ["record", "some-run", "--tensorboard", str(board), "--connect", free_endpoint(),
                     "--duration", "5"]):
        assert main(command) == 2
        err = capsys.readouterr().err
        assert err == "zenrl: error: --tensorboard needs the tensorboard package: pip install 'zenrl[tensorboard]'\n"
    with pytest.raises(zenrl.ConfigError, match=r"pip install 'zenrl\[tensorboard\]'"):
        zenrl.train("ppo", mode="inprocess", run_dir=run_dir, tensorboard=board)
    assert not run_dir.exists() and not board.exists()
    assert opened == []  # record did not connect first


def test_record_writes_a_running_runs_metrics_with_the_same_writer(tmp_path):
    endpoint, run_id = free_endpoint(), "going"
    keys = keys_for(run_id)
    config = get_algorithm("dqn").config(run_id=run_id).to_dict()
    stop = threading.Event()
    with open_hub([endpoint]) as hub:  # a learner and an actor of a run already going, as far as record sees
        learner, actor = metrics_publisher(hub, keys.metrics("learner", "0")), metrics_publisher(hub, keys.metrics(
            "actor", "3"))
        config_pub = reliable_publisher(hub, keys.config)

        def publish() -> None:
            step = 0
            while not stop.is_set():
                step += 512
                for publisher, role, source, values in (
                        (learner, "learner", "0", {"env_steps": step, "loss_q": 1.0 / step}),
                        (actor, "actor", "3", {"env_steps": step + 7, "steps_per_s": 100.0 + step})):
                    publisher.put(encode_metrics(Metrics(run_id, role, source, socket.gethostname(), os.getpid(),
                                                         time.time(), values)))
                config_pub.put(encode_run_config(RunConfig(run_id, config)))
                time.sleep(0.03)

        publishing = threading.Thread(target=publish, daemon=True)
        publishing.start()
        try:
            assert main(["record", run_id, "--connect", endpoint, "--tensorboard", str(tmp_path / "board"),
                         "--out", str(tmp_path / "record.csv"), "--duration", "1.5"]) == 0
        finally:
            stop.set()
            publishing.join()
    events = read_events(tmp_path / "board" / run_id)  # a bare run id: DIR/<run id>
    losses, actor_rates = events.Scalars("learner/loss_q"), events.Scalars("actor/3/steps_per_s")
    assert len(losses) >= 10 and len(actor_rates) >= 10
    assert all(event.value == pytest.approx(1.0 / event.step) for event in losses)
    learner_steps = {event.step for event in losses}
    # an actor's values at the newest learner record's env steps (published just before it, here)
    assert all(event.step in learner_steps and event.value == 100.0 + event.step for event in actor_rates[1:])
    assert '"algo": "dqn"' in text(events, "config")  # the config the learner publishes
    rows = pd.read_csv(tmp_path / "record.csv")  # the CSV, from the same records
    assert sorted(rows[rows.name == "loss_q"].value) == pytest.approx(sorted(event.value for event in losses))
