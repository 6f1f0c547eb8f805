"""A user's run is never lost: refusals before any file is touched, signals that never interrupt the
final save, run files others can read, and one-line errors that name the file or flag."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.helpers import TINY_FLAGS as TINY
from tests.helpers import survivors
from tests.rundirs.test_run_safety import error_of, snapshot
from zenrl.cli.commands import main


@pytest.mark.slow
def test_a_directory_that_holds_a_run_is_refused_and_left_as_it_was(ppo_copy, capsys):
    before = snapshot(ppo_copy)
    assert main(["train", "--algo", "ppo", *TINY, "--run-dir", str(ppo_copy)]) == 2
    err = error_of(capsys)
    assert "holds a run already" in err and f"--resume {ppo_copy}" in err and "--overwrite" in err
    assert snapshot(ppo_copy) == before
    assert main(["train", "--algo", "ppo", *TINY, "--seed", "1", "--run-dir", str(ppo_copy), "--overwrite"]) == 0
    assert '"seed": 1' in (ppo_copy / "config.json").read_text()


def start_training(run_dir: Path, *flags: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "zenrl", "train", "--algo", "ppo", "--steps", "50000000",
                             "--eval-episodes", "5", "--run-dir", str(run_dir), *flags],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)


def wait_for_rows(run_dir: Path, timeout_s: float = 60) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        metrics = run_dir / "metrics.csv"
        if metrics.exists() and metrics.read_text().count("\n") > 3:
            return
        time.sleep(0.2)
    raise AssertionError(f"no training rows in {run_dir} after {timeout_s} s")


def assert_finished_cleanly(run_dir: Path, stopped_by: str) -> None:
    import json
    for name in ("checkpoint.pt", "summary.json", "visited.npz"):
        assert (run_dir / name).exists(), name
    assert not list(run_dir.glob(".*.tmp")), "a temporary file was left behind"
    assert json.loads((run_dir / "summary.json").read_text())["stopped_by"] == stopped_by


@pytest.mark.slow
def test_a_second_ctrl_c_does_not_interrupt_the_final_save(tmp_path):
    run_dir = tmp_path / "run"
    training = start_training(run_dir)
    try:
        wait_for_rows(run_dir)
        os.killpg(training.pid, signal.SIGINT)  # a terminal's Ctrl-C reaches the whole process group
        time.sleep(0.05)
        os.killpg(training.pid, signal.SIGINT)
        out, err = training.communicate(timeout=60)
    finally:
        training.kill()
    assert training.returncode == 130, err
    assert "still writing the checkpoint" in err and "Traceback" not in err
    assert_finished_cleanly(run_dir, "SIGINT")


@pytest.mark.slow
def test_a_third_signal_forces_the_exit_and_leaves_no_process_or_temporary_file(tmp_path):
    run_dir = tmp_path / "run"
    training = start_training(run_dir)
    try:
        wait_for_rows(run_dir)
        children = [int(p) for p in subprocess.run(["pgrep", "-P", str(training.pid)], capture_output=True,
                                                   text=True).stdout.split()]
        for _ in range(3):
            training.send_signal(signal.SIGINT)
            time.sleep(0.02)
        _, err = training.communicate(timeout=30)
    finally:
        training.kill()
    assert training.returncode == 130
    assert children and not survivors(children, timeout_s=10)
    assert not list(run_dir.glob(".*.tmp"))
    if "forced to stop" in err:  # said as a warning, which --quiet passes, and without claiming files are gone
        assert "warning: forced to stop" in err and "no final checkpoint" not in err, err


@pytest.mark.slow
def test_sigterm_stops_an_inprocess_run_as_ctrl_c_does(tmp_path):
    run_dir = tmp_path / "run"
    training = start_training(run_dir, "--mode", "inprocess")
    try:
        wait_for_rows(run_dir)
        training.send_signal(signal.SIGTERM)
        _, err = training.communicate(timeout=60)
    finally:
        training.kill()
    assert training.returncode == 130, err
    assert_finished_cleanly(run_dir, "SIGTERM")


@pytest.mark.slow
@pytest.mark.parametrize("sig, delay_s", [(signal.SIGTERM, 0.3), (signal.SIGINT, 1.0), (signal.SIGTERM, 2.5)])
def test_a_stop_in_the_first_seconds_is_quick_quiet_and_truthful(tmp_path, sig, delay_s):
    run_dir = tmp_path / "run"
    training = start_training(run_dir, "--mode", "processes")
    try:
        time.sleep(delay_s)
        children = [int(p) for p in subprocess.run(["pgrep", "-P", str(training.pid)], capture_output=True,
                                                   text=True).stdout.split()]
        started = time.monotonic()
        os.killpg(training.pid, sig)
        _, err = training.communicate(timeout=30)
        took = time.monotonic() - started
    finally:
        training.kill()
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert took < 8.0, f"took {took:.1f} s to stop"
    # An interpreter started early for the learner ends with the command, not when its imports are done
    assert not survivors(children, timeout_s=0.5 if "before starting" in err else 5.0), err
    # 143: SIGTERM came before there was anything to stop; -15: before the interpreter ran any of zenrl
    assert training.returncode in (130, 143, -15), err
    if "last checkpoint is in" in err or "--resume" in err:
        assert (run_dir / "checkpoint.pt").exists(), err


@pytest.mark.slow
def test_a_run_whose_output_pipe_closes_still_finishes_and_writes_everything(tmp_path):
    run_dir = tmp_path / "run"
    shell = (f"{sys.executable} -m zenrl train --algo ppo --mode inprocess --steps 30000 --eval-episodes 2 "
             f"--progress-every 0.2 --run-dir {run_dir} | head -1")
    result = subprocess.run(["bash", "-c", shell], capture_output=True, text=True, timeout=120)
    assert "Traceback" not in result.stderr and "BrokenPipeError" not in result.stderr, result.stderr
    assert_finished_cleanly(run_dir, None)


@pytest.mark.slow
def test_sighup_stops_an_inprocess_run_as_sigterm_does(tmp_path):
    run_dir = tmp_path / "run"
    training = start_training(run_dir, "--mode", "inprocess")
    try:
        wait_for_rows(run_dir)
        os.killpg(training.pid, signal.SIGHUP)  # the terminal closed
        training.communicate(timeout=60)
    finally:
        training.kill()
    assert training.returncode == 130
    assert_finished_cleanly(run_dir, "SIGHUP")


def _warm_interpreters() -> set[int]:
    found = subprocess.run(["pgrep", "-f", "zenrl.launch.child --warm"], capture_output=True, text=True).stdout
    return {int(pid) for pid in found.split()}


def _early_learners_started_by(command: subprocess.Popen, before: set[int], timeout_s: float = 20) -> set[int]:
    """The early learner interpreters that appeared since ``before``, looked for while ``command`` runs:
    once the command is gone, its early learner may end at once."""
    deadline = time.monotonic() + timeout_s
    started: set[int] = set()
    while not started and command.poll() is None and time.monotonic() < deadline:
        started = _warm_interpreters() - before
        time.sleep(0.05)
    return started


@pytest.mark.slow
def test_a_command_that_starts_no_run_leaves_no_early_learner_behind(tmp_path):
    before = _warm_interpreters()
    refused = subprocess.Popen([sys.executable, "-m", "zenrl", "train", "--gamma", "5",
                                "--run-dir", str(tmp_path / "r")],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    started = _early_learners_started_by(refused, before)
    _, err = refused.communicate(timeout=60)
    assert refused.returncode == 2 and "--gamma" in err
    assert started, "the command started no learner interpreter early, so this test shows nothing"
    assert not survivors(sorted(started), timeout_s=30), "an early learner outlived the command that refused to run"
    assert not (tmp_path / "r").exists()


@pytest.mark.slow
def test_the_learner_of_a_run_is_the_interpreter_started_early(tmp_path):
    run_dir = tmp_path / "run"
    training = start_training(run_dir)
    try:
        wait_for_rows(run_dir)
        children = subprocess.run(["pgrep", "-P", str(training.pid)], capture_output=True, text=True).stdout.split()
        commands = [Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0") for pid in children]
        # one learner, the warm one (the actors import while the learner starts, but warm for the actor role)
        assert sum(b"--warm" in command and b"learner" in command for command in commands) == 1, commands
        os.killpg(training.pid, signal.SIGINT)
        training.communicate(timeout=60)
    finally:
        training.kill()
    assert training.returncode == 130
    assert_finished_cleanly(run_dir, "SIGINT")


@pytest.mark.slow
def test_an_inprocess_run_from_a_config_file_lets_its_early_learner_go(tmp_path):
    """--mode inprocess from a --config file is not seen before the command's imports: the interpreter
    started for a learner must not idle through the whole in-process run."""
    settings = tmp_path / "settings.json"
    settings.write_text('{"mode": "inprocess"}')
    before = _warm_interpreters()
    training = start_training(tmp_path / "run", "--config", str(settings))
    try:
        started = _early_learners_started_by(training, before)
        assert started, "no learner interpreter was started early, so this test shows nothing"
        wait_for_rows(tmp_path / "run")  # the in-process run is training
        assert not survivors(sorted(started), timeout_s=20), "the early learner idles beside an in-process run"
        assert training.poll() is None
        os.killpg(training.pid, signal.SIGINT)
        training.communicate(timeout=60)
    finally:
        training.kill()
    assert training.returncode == 130
