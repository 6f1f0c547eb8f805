"""A run directory in use is locked: a second run, resume or overwrite of it is refused, naming the
holder's pid, with nothing in the directory changed; the lock goes with its holder, even one killed
with SIGKILL; readers need no lock."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.helpers import alive, children_by_role
from zenrl.cli.commands import main
from zenrl.launch.runlock import LOCK_FILE, RunLock, held_by

TINY = ["--mode", "inprocess", "--steps", "4096", "--eval-episodes", "1", "--progress-every", "0"]


HOLD = ("import sys, time; from zenrl.launch.runlock import RunLock; lock = RunLock(); "
        "print(lock.try_acquire(sys.argv[1]), flush=True); time.sleep(600)")


def snapshot(run_dir: Path) -> dict[str, tuple[bytes, int]]:
    """Every file of the directory, its bytes and its mtime."""
    return {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in sorted(run_dir.iterdir()) if p.is_file()}


@pytest.fixture
def holder():
    """Start a process that locks a run directory and then sleeps; killed with SIGKILL at the end."""
    started = []

    def hold(run_dir: Path) -> subprocess.Popen:
        process = subprocess.Popen([sys.executable, "-c", HOLD, str(run_dir)], stdout=subprocess.PIPE, text=True)
        started.append(process)
        assert process.stdout.readline().strip() == "True", "the holder did not get the lock"
        return process

    yield hold
    for process in started:
        process.kill()
        process.wait(timeout=10)


def error_of(capsys) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return err


@pytest.mark.slow
def test_a_locked_run_is_refused_to_train_resume_and_overwrite_and_left_as_it_was(ppo_copy, holder, capsys):
    run_dir = ppo_copy
    process = holder(run_dir)
    before = snapshot(run_dir)
    assert LOCK_FILE in before
    for command in (["train", "--algo", "ppo", *TINY, "--run-dir", str(run_dir)],
                    ["train", "--resume", str(run_dir), "--steps", "8192"],
                    ["train", "--algo", "ppo", *TINY, "--run-dir", str(run_dir), "--overwrite"]):
        assert main(command) == 2, command
        err = error_of(capsys)
        assert f"in use by pid {process.pid}" in err and f"kill {process.pid}" in err, err
        assert snapshot(run_dir) == before, command
    # Readers need no lock
    assert main(["eval", str(run_dir), "--episodes", "1", "--json"]) == 0
    from zenrl import Run
    assert len(Run(run_dir).metrics) > 0
    # The kernel lets go of a killed holder's lock: its stale .lock is taken over, and removed at the end
    process.send_signal(signal.SIGKILL)
    process.wait(timeout=10)
    assert (run_dir / LOCK_FILE).exists()
    assert main(["train", "--resume", str(run_dir), "--steps", "8192"]) == 0
    assert json.loads((run_dir / "summary.json").read_text())["env_steps"] >= 8192
    assert not (run_dir / LOCK_FILE).exists()


@pytest.mark.slow
def test_a_run_dir_being_claimed_is_refused_before_any_run_file_is_there(tmp_path, holder, capsys):
    """Two zenrl train --run-dir X started together: the one that locked X first has written nothing yet."""
    run_dir = tmp_path / "run"
    process = holder(run_dir)
    assert main(["train", "--algo", "ppo", *TINY, "--run-dir", str(run_dir)]) == 2
    assert f"--run-dir {run_dir}: in use by pid {process.pid}" in error_of(capsys)
    assert [p.name for p in run_dir.iterdir()] == [LOCK_FILE]
    # A resume of it, before its first checkpoint, names the holder, not the checkpoint it lacks
    (run_dir / "config.json").write_text("{}\n")
    assert main(["train", "--resume", str(run_dir)]) == 2
    err = error_of(capsys)
    assert f"--resume {run_dir}: in use by pid {process.pid}" in err and "checkpoint" not in err, err


@pytest.mark.slow
def test_the_run_that_is_going_keeps_its_files_when_a_resume_of_it_is_refused(tmp_path):
    """The issue's case: a resume started while the run trains in its directory."""
    run_dir = tmp_path / "run"
    first = subprocess.Popen([sys.executable, "-m", "zenrl", "train", "--algo", "ppo", "--mode", "inprocess",
                              "--steps", "50000000", "--checkpoint-every", "1", "--eval-episodes", "1",
                              "--progress-every", "0", "--run-dir", str(run_dir)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not (run_dir / "checkpoint.pt").exists():
            assert first.poll() is None and time.monotonic() < deadline, "the first run wrote no checkpoint"
            time.sleep(0.1)
        second = subprocess.run([sys.executable, "-m", "zenrl", "train", "--resume", str(run_dir), "--steps",
                                 "60000000"], capture_output=True, text=True, timeout=120)
        assert second.returncode == 2, second.stderr
        assert f"in use by pid {first.pid}" in second.stderr and "Traceback" not in second.stderr
        first.send_signal(signal.SIGINT)
        first.communicate(timeout=60)
    finally:
        first.kill()
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["stopped_by"] == "SIGINT"
    last_row = (run_dir / "metrics.csv").read_text().splitlines()[-1].split(",")
    assert int(last_row[2]) <= summary["env_steps"]  # metrics.csv is the first run's, to its end
    assert not (run_dir / LOCK_FILE).exists()


@pytest.mark.slow
def test_a_learner_whose_supervisor_was_killed_holds_the_lock_for_its_final_save(tmp_path):
    """In processes mode the supervisor shares the lock with its learner; killed with SIGKILL, it leaves the
    learner holding it for its final checkpoint and summary, with its own pid in .lock."""
    run_dir = tmp_path / "run"
    supervisor = subprocess.Popen([sys.executable, "-m", "zenrl", "train", "--algo", "ppo", "--mode", "processes",
                                   "--steps", "50000000", "--checkpoint-every", "1", "--eval-episodes", "200",
                                   "--progress-every", "0", "--run-dir", str(run_dir)],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    learner = None
    try:
        deadline = time.monotonic() + 120
        while not (run_dir / "checkpoint.pt").exists():
            assert supervisor.poll() is None and time.monotonic() < deadline, "the run wrote no checkpoint"
            time.sleep(0.1)
        assert held_by(run_dir) == f"pid {supervisor.pid}"
        learner = children_by_role(supervisor.pid)["learner"]
        supervisor.send_signal(signal.SIGKILL)
        supervisor.wait(timeout=10)
        refused = False
        deadline = time.monotonic() + 60
        while alive(learner) and time.monotonic() < deadline:
            if held_by(run_dir) == f"pid {learner}":
                lock = RunLock()
                refused = not lock.try_acquire(run_dir)
                lock.release()
                break
            time.sleep(0.01)
        assert refused, "the learner wrote its final save without the run directory's lock"
        while alive(learner) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert json.loads((run_dir / "summary.json").read_text())["stopped_by"] == "supervisor gone"
        assert not (run_dir / LOCK_FILE).exists()
    finally:
        supervisor.kill()
        if learner is not None and alive(learner):
            os.kill(learner, signal.SIGKILL)
