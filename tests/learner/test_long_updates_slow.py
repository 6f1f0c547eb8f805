"""A stop during an update that lasts minutes: Ctrl-C, or the supervisor killed, ends the update at its
next gradient step, and the checkpoint and summary are written, within seconds. The learner holds the run
directory's lock while it can write (shared by its supervisor), so a resume started meanwhile is refused
until it has let go, and the learner never writes over a run resumed after it."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from tests.helpers import alive
from zenrl.launch.runlock import LOCK_FILE, RunLock

# One PPO update of 4096 env steps in 256-step minibatches of a 512x512 network, 200 epochs: 3,200
# gradient steps, minutes on this machine (one step takes tens of milliseconds), while the actor fills a
# batch in a second or two. A checkpoint is due every second: none for CHECKPOINT_GAP_S means an update.
LONG_UPDATES = ["train", "--algo", "ppo", "--mode", "processes", "--steps", "100000000", "--batch-steps", "4096",
                "--minibatch-size", "256", "--epochs", "200", "--hidden", "512,512", "--checkpoint-every", "1",
                "--eval-episodes", "1", "--progress-every", "0"]
CHECKPOINT_GAP_S = 4.0
STOPS_WITHIN_S = 20.0  # a gradient step, the final checkpoint, one evaluation episode, the summary


def start(run_dir: Path, log: Path) -> subprocess.Popen:
    with open(log, "w") as out:
        return subprocess.Popen([sys.executable, "-m", "zenrl", *LONG_UPDATES, "--run-dir", str(run_dir)],
                                stdout=out, stderr=subprocess.STDOUT)


def wait_inside_an_update(run: subprocess.Popen, run_dir: Path, log: Path) -> int:
    """Once a checkpoint was written and none since for CHECKPOINT_GAP_S: the learner is in an update.
    Returns the learner's pid."""
    checkpoint = run_dir / "checkpoint.pt"
    deadline = time.monotonic() + 300
    while True:
        assert run.poll() is None, f"the run ended: {log.read_text()}"
        assert time.monotonic() < deadline, f"no long update began within 300 s: {log.read_text()}"
        if checkpoint.exists() and time.time() - checkpoint.stat().st_mtime > CHECKPOINT_GAP_S:
            return learner_of(run.pid)
        time.sleep(0.2)


def learner_of(supervisor: int) -> int:
    for pid in (int(p) for p in os.listdir("/proc") if p.isdigit()):
        try:
            stat = Path(f"/proc/{pid}/stat").read_text()
            cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        # zenrl train starts its learner's interpreter first of all, as "zenrl.launch.child --warm learner"
        if int(stat.rsplit(")", 1)[1].split()[1]) == supervisor and b"learner" in cmdline:
            return pid
    raise AssertionError(f"no learner process of supervisor {supervisor}")


def kill_all(*pids: int) -> None:
    for pid in pids:
        if alive(pid):
            os.kill(pid, signal.SIGKILL)


@pytest.mark.slow
def test_ctrl_c_during_a_long_update_ends_it_and_writes_the_checkpoint_and_summary(tmp_path):
    run_dir, log = tmp_path / "run", tmp_path / "log"
    run = start(run_dir, log)
    learner = None
    try:
        learner = wait_inside_an_update(run, run_dir, log)
        stopped_at = time.monotonic()
        run.send_signal(signal.SIGINT)
        code = run.wait(timeout=120)
        took = time.monotonic() - stopped_at
    finally:
        run.kill()
        if learner is not None:
            kill_all(learner)
    output = log.read_text()
    assert code == 130 and took < STOPS_WITHIN_S, (code, took, output)
    assert "a stop came during update" in output and "Traceback" not in output, output
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["stopped_by"] == "SIGINT" and summary["updates"] >= 1
    assert not (run_dir / LOCK_FILE).exists()


@pytest.mark.slow
def test_a_learner_whose_supervisor_is_killed_mid_update_stops_within_seconds_holding_the_lock(tmp_path):
    """Until its summary is written, the orphaned learner holds the lock: no other process can take the
    directory. It stops within seconds, and a resume after it continues the run."""
    run_dir, log = tmp_path / "run", tmp_path / "log"
    run = start(run_dir, log)
    learner = None
    try:
        learner = wait_inside_an_update(run, run_dir, log)
        run.send_signal(signal.SIGKILL)
        run.wait(timeout=10)
        killed_at, tries = time.monotonic(), 0
        while not (run_dir / "summary.json").exists() and time.monotonic() - killed_at < STOPS_WITHIN_S + 30:
            lock = RunLock()
            taken = lock.try_acquire(run_dir)
            lock.release()
            assert not taken, "another process took the run directory while its learner could still write"
            tries += 1
            time.sleep(0.05)
        while alive(learner) and time.monotonic() - killed_at < STOPS_WITHIN_S + 30:
            time.sleep(0.1)
        took = time.monotonic() - killed_at
        assert not alive(learner), f"the orphaned learner ran on for {took:.0f} s"
    finally:
        run.kill()
        if learner is not None:
            kill_all(learner)
    output = log.read_text()
    assert tries and took < STOPS_WITHIN_S, (took, output)  # the update, minutes long, ended early
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["stopped_by"] == "supervisor gone"
    assert not (run_dir / LOCK_FILE).exists()
    done = torch.load(run_dir / "checkpoint.pt", weights_only=True)["counters"]["env_steps"]
    assert done == summary["env_steps"]  # the final save holds everything the learner did
    # A resume now continues the run (to just past it: no update, which would take minutes, is due)
    resume = subprocess.run([sys.executable, "-m", "zenrl", "train", "--resume", str(run_dir), "--steps",
                             str(done + 1)], capture_output=True, text=True, timeout=300)
    assert resume.returncode == 0, resume.stdout + resume.stderr
    assert json.loads((run_dir / "summary.json").read_text())["env_steps"] > done
