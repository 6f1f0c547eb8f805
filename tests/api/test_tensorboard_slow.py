"""``--tensorboard DIR``: every learner and actor metric as a TensorBoard scalar against env steps, live,
with the run's config as text, from ``zenrl train`` (and ``zenrl.train``) and from ``zenrl record`` of
a run already going; read back here with TensorBoard's own reader. Without the tensorboard package the
flag is refused in one line that names the extra, before any file is written."""
from __future__ import annotations

import pandas as pd
import pytest

import zenrl
from tests.api.test_tensorboard import assert_every_row_is_a_point, read_events, text
from tests.helpers import training_and_its_record


@pytest.mark.slow
def test_zenrl_train_in_processes_mode_writes_the_learners_and_actors_scalars_to_the_end(tmp_path):
    run_dir, board = tmp_path / "run", tmp_path / "board"
    run = zenrl.train("ppo", mode="processes", steps=8192, envs_per_actor=8, eval_episodes=1, progress_every=0,
                      run_dir=run_dir, tensorboard=board, eval_every=2048, eval_every_episodes=1)
    events = read_events(board / "run")
    assert_every_row_is_a_point(events, run.metrics)
    steps = events.Scalars("learner/env_steps")
    assert steps[-1].step == run.summary["env_steps"]  # the learner's last record, published as the run ended
    assert events.Scalars("actor/0/env_steps") and events.Scalars("learner/loss_policy")
    assert '"mode": "processes"' in text(events, "config")


@pytest.mark.slow
def test_zenrl_train_and_zenrl_record_of_a_processes_mode_run_write_every_row(tmp_path):
    import signal
    run_dir, board, recorded = tmp_path / "run", tmp_path / "board", tmp_path / "recorded"
    flags = ["--algo", "ppo", "--steps", "40000", "--envs-per-actor", "8", "--eval-episodes", "1", "--eval-every",
             "8192", "--eval-every-episodes", "1", "--progress-every", "0", "--tensorboard", str(board)]
    with training_and_its_record(run_dir, recorded, flags) as (training, record):
        out, err = training.communicate(timeout=240)
        assert training.returncode == 0, err
        record.send_signal(signal.SIGINT)  # the run has ended: record's events are all written as it stops
        _, record_err = record.communicate(timeout=60)
    metrics = pd.read_csv(run_dir / "metrics.csv")
    assert_every_row_is_a_point(read_events(board / "run"), metrics)  # zenrl train --tensorboard: every row
    events = read_events(recorded / "run")
    first = min(event.step for event in events.Scalars("episode/episode_length"))
    # zenrl record, from the moment it reached the run: every row from the first it received on
    assert first < metrics.env_steps.max() / 2, "record reached the run late"
    assert_every_row_is_a_point(events, metrics, after_step=first)
    assert "Traceback" not in record_err
