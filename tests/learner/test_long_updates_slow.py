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

from tests.helpers import alive, children_by_role
from zenrl.launch.runlock import LOCK_FILE, RunLock

# One PPO update of 4096 env steps in 256-step minibatches of a 512x512 network, 200 epochs: 3,200
# gradient steps, minutes on this machine (one step takes tens of milliseconds), while the actor fills a
# batch in a second or two.
LONG_UPDATES = ["train", "--algo", "ppo", "--mode", "processes", "--steps", "100000000", "--batch-steps", "4096",
                "--minibatch-size", "256", "--epochs", "200", "--hidden", "512,512", "--checkpoint-every", "1",
                "--eval-episodes", "1", "--progress-every", "0"]
STOPS_WITHIN_S = 20.0  # a gradient step, the final checkpoint, one evaluation episode, the summary
# Inside an update the learner computes while its actor, its credit window spent (the batch being learned
# from and the next), only waits. Both are counted in the learner's own CPU seconds, not the clock's, so a
# slow or busy machine (two CPU-bound processes beside the run leave it part of a core) stretches the
# window without changing what it holds. LEARNER_CPU_S is more than twice the learner's whole start-up and
# first batch (3 s, part of it while its actor imports alike), and about a tenth of the update's 3,200 gradient
# steps. A waiting actor wakes every half millisecond to poll: through an update on a loaded machine it used
# a fifth of the learner's CPU (1.2 s against 6.3 s); an importing or acting one uses as much as the
# learner or more. IDLE_SHARE lies between the two.
LEARNER_CPU_S = 8.0
IDLE_SHARE = 0.5
TICKS_PER_S = os.sysconf("SC_CLK_TCK")


def start(run_dir: Path, log: Path) -> subprocess.Popen:
    with open(log, "w") as out:
        return subprocess.Popen([sys.executable, "-m", "zenrl", *LONG_UPDATES, "--run-dir", str(run_dir)],
                                stdout=out, stderr=subprocess.STDOUT)


def wait_inside_an_update(run: subprocess.Popen, log: Path) -> int:
    """Once the learner has used LEARNER_CPU_S of CPU while its actor used at most IDLE_SHARE of that: the
    learner is in an update. Returns the learner's pid."""
    deadline = time.monotonic() + 300
    samples = []  # (learner's CPU seconds, actor's), oldest first
    while True:
        assert run.poll() is None, f"the run ended: {log.read_text()}"
        assert time.monotonic() < deadline, f"no long update began within 300 s: {log.read_text()}"
        roles = children_by_role(run.pid)
        if {"learner", "actor"} <= roles.keys():
            samples.append((cpu_s(roles["learner"]), cpu_s(roles["actor"])))
            learner_now, actor_now = samples[-1]
            window = [s for s in samples if learner_now - s[0] >= LEARNER_CPU_S]
            if window and actor_now - window[-1][1] <= IDLE_SHARE * (learner_now - window[-1][0]):
                return roles["learner"]
        time.sleep(0.2)


def cpu_s(pid: int) -> float:
    """The CPU seconds process ``pid`` has used, in user and kernel mode (utime and stime of its stat)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICKS_PER_S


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
        learner = wait_inside_an_update(run, log)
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
        learner = wait_inside_an_update(run, log)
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
