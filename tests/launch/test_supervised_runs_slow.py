"""Supervised multi-process runs: restarts, signals, resume, live metrics subscribers, eval."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pandas as pd
import pytest
import torch

from tests.helpers import alive, free_endpoint, survivors, until
from zenrl.launch.watch import metrics_messages
from zenrl.protocol.session import open_client


def start_training(run_dir: Path, run_id: str, *flags: str) -> tuple[subprocess.Popen, str]:
    endpoint = free_endpoint()
    process = subprocess.Popen([sys.executable, "-m", "zenrl", "train", "--mode", "processes", "--run-id", run_id,
                                "--listen", endpoint, "--run-dir", str(run_dir), "--progress-every", "0", *flags],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    return process, endpoint


def wait_for_metrics(endpoint: str, run_id: str, condition, timeout_s: float = 60.0) -> dict:
    """Metrics messages (by (role, id)) until ``condition(latest)`` holds; returns the latest of each."""
    latest: dict[tuple[str, str], object] = {}
    with open_client([endpoint], wait_s=timeout_s) as session:  # a learner that never listens fails, not hangs
        for message in metrics_messages(session, run_id, timeout_s):
            latest[(message.role, message.source_id)] = message
            if condition(latest):
                return latest
    raise AssertionError(f"metrics never met the condition; saw {sorted(latest)}")


@pytest.mark.slow
def test_an_actor_killed_with_sigkill_is_restarted_and_the_run_still_solves(tmp_path):
    run_dir = tmp_path / "run"
    # A whole budget, not --stop-when-solved: the policy that first solves can evaluate greedily below -100.
    training, endpoint = start_training(run_dir, "kill-actor", "--steps", "250000")
    try:
        seen = wait_for_metrics(endpoint, "kill-actor", lambda m: ("actor", "0") in m and ("learner", "0") in m
                                and m[("learner", "0")].values["env_steps"] > 50_000)
        first_pid = seen[("actor", "0")].pid
        os.kill(first_pid, signal.SIGKILL)
        # the new actor reports as soon as it starts, before it holds weights; then it rejoins with them
        wait_for_metrics(endpoint, "kill-actor", lambda m: ("actor", "0") in m and m[("actor", "0")].pid != first_pid
                         and m[("actor", "0")].values["policy_version"] > 0)
        out, _ = training.communicate(timeout=240)
    finally:
        training.kill()
    assert training.returncode == 0, out
    assert "actor 0 exited (code -9); restarting" in out
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["actor_restarts"] == 1 and summary["solved"], summary
    assert summary["eval_mean"] >= -100, summary


@pytest.mark.slow
def test_sigterm_stops_every_process_and_leaves_a_loadable_checkpoint(tmp_path):
    run_dir = tmp_path / "run"
    training, endpoint = start_training(run_dir, "sigterm", "--steps", "50000000", "--actors", "2")
    try:
        seen = wait_for_metrics(endpoint, "sigterm", lambda m: {("actor", "0"), ("actor", "1"), ("learner", "0")}
                                <= set(m) and m[("learner", "0")].values["env_steps"] > 20_000)
        pids = [m.pid for m in seen.values()]
        started = time.monotonic()
        training.send_signal(signal.SIGTERM)
        out, _ = training.communicate(timeout=30)
        took = time.monotonic() - started
    finally:
        training.kill()
    assert took < 15, f"took {took:.1f} s to stop"
    assert training.returncode == 130, out  # interrupted, said so
    assert not [pid for pid in pids if alive(pid)], "a child outlived the run"
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["stopped_by"] == "SIGTERM" and summary["env_steps"] > 20_000
    checkpoint = torch.load(run_dir / "checkpoint.pt", weights_only=True)
    assert checkpoint["counters"]["env_steps"] == summary["env_steps"]
    assert not list(run_dir.glob("*.tmp")) and not list(run_dir.glob(".*.tmp"))  # no half-written file


@pytest.mark.slow
def test_a_learner_killed_with_sigkill_is_resumed_and_its_counters_continue(tmp_path):
    # A budget no machine trains through before the kill: the kill comes once a checkpoint past 40k steps
    # is on disk, and the resume's --steps sets the budget it finishes.
    run_dir = tmp_path / "run"
    training, endpoint = start_training(run_dir, "resume", "--steps", "20000000", "--checkpoint-every", "1",
                                        "--eval-episodes", "5")
    try:
        seen = wait_for_metrics(endpoint, "resume", lambda m: ("learner", "0") in m)
        saved = until(lambda: checkpointed_steps(run_dir / "checkpoint.pt") > 40_000, timeout_s=240,
                      between=lambda: time.sleep(0.2))
        assert saved, "no checkpoint past 40k env steps within 240 s"
        os.kill(seen[("learner", "0")].pid, signal.SIGKILL)
        out, _ = training.communicate(timeout=60)
    finally:
        training.kill()
    assert training.returncode == 2 and "--resume" in out, out
    checkpoint = torch.load(run_dir / "checkpoint.pt", weights_only=True)
    saved_steps, saved_version = checkpoint["counters"]["env_steps"], checkpoint["counters"]["version"]
    assert 40_000 < saved_steps < 20_000_000
    budget = saved_steps + 60_000

    resumed = subprocess.run([sys.executable, "-m", "zenrl", "train", "--resume", str(run_dir), "--steps", str(budget)],
                             capture_output=True, text=True, timeout=240)
    assert resumed.returncode == 0, resumed.stdout + resumed.stderr
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["env_steps"] >= budget
    assert summary["weights_version"] > saved_version
    metrics = pd.read_csv(run_dir / "metrics.csv")
    updates = metrics[metrics.kind == "update"]
    assert updates["env_steps"].is_monotonic_increasing  # one continuous history, no restart from zero
    assert updates["updates"].diff().dropna().eq(1).all()
    assert (updates["env_steps"] > saved_steps).any() and (updates["env_steps"] <= saved_steps).any()


def checkpointed_steps(path: Path) -> int:
    """The env steps of the checkpoint at ``path`` (written atomically), 0 while there is none."""
    try:
        return int(torch.load(path, weights_only=True)["counters"]["env_steps"])
    except FileNotFoundError:
        return 0


@pytest.mark.slow
def test_watch_json_receives_metrics_from_a_running_training(tmp_path):
    run_dir = tmp_path / "run"
    training, endpoint = start_training(run_dir, "watched", "--steps", "1000000", "--eval-episodes", "2")
    csv_path = tmp_path / "metrics_record.csv"
    try:
        wait_for_metrics(endpoint, "watched", lambda m: ("actor", "0") in m)  # the run is under way
        # By its run directory, which names the run id and (in endpoint.txt) the port, not the default one
        watching = subprocess.Popen([sys.executable, "-m", "zenrl", "watch", str(run_dir), "--json", "--duration",
                                     "5"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        recording = subprocess.Popen([sys.executable, "-m", "zenrl", "record", "watched", "--connect", endpoint,
                                      "--out", str(csv_path), "--duration", "5"], stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True)
        watched, watch_err = watching.communicate(timeout=60)
        _, record_err = recording.communicate(timeout=60)
        training.terminate()
        training_out, _ = training.communicate(timeout=60)
    finally:
        training.kill()
    assert f"zenrl watch {run_dir}" in training_out  # the command to watch it is printed at the start
    watcher = subprocess.CompletedProcess(watching.args, watching.returncode, watched, watch_err)
    recorder = subprocess.CompletedProcess(recording.args, recording.returncode, "", record_err)
    assert watcher.returncode == 0, watcher.stderr
    messages = [json.loads(line) for line in watcher.stdout.splitlines()]
    roles = {(m["role"], m["source_id"]) for m in messages}
    assert {("learner", "0"), ("actor", "0")} <= roles
    learner = [m for m in messages if m["role"] == "learner"]
    assert all({"host", "pid", "timestamp"} <= set(m) for m in messages)
    assert learner[-1]["values"]["env_steps"] > learner[0]["values"]["env_steps"] > 0
    assert learner[-1]["values"]["actors_alive"] == 1
    assert recorder.returncode == 0, recorder.stderr
    frame = pd.read_csv(csv_path)
    assert list(frame.columns) == ["timestamp", "run_id", "role", "source_id", "host", "pid", "name", "value"]
    assert {"env_steps", "steps_per_s"} <= set(frame[frame.role == "learner"].name)


@pytest.mark.slow
def test_learner_actor_and_watcher_meet_through_a_zenrl_router(tmp_path):
    hub, own = free_endpoint(), free_endpoint()
    router = subprocess.Popen([sys.executable, "-m", "zenrl", "router", "--listen", hub, "--duration", "120"],
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    run_dir = tmp_path / "run"
    learner = subprocess.Popen([sys.executable, "-m", "zenrl", "learner", "--listen", own, "--connect", hub,
                                "--run-id", "routed", "--steps", "60000", "--eval-episodes", "2",
                                "--progress-every", "0", "--run-dir", str(run_dir)],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    watcher = None
    try:
        # The watcher watches until the run is over, however long the machine takes to start the roles. The
        # learner publishes its metrics every second while it waits for an actor: once the watcher has shown
        # one, the actor starts, and the watcher then sees its metrics while it acts.
        watcher = subprocess.Popen([sys.executable, "-m", "zenrl", "watch", "routed", "--connect", hub, "--json",
                                    "--duration", "240"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        roles: list[str] = []
        threading.Thread(target=lambda: roles.extend(json.loads(line)["role"] for line in watcher.stdout),
                         daemon=True).start()
        deadline = time.monotonic() + 120
        while "learner" not in roles and time.monotonic() < deadline and learner.poll() is None:
            time.sleep(0.05)
        assert "learner" in roles, "the watcher never showed the learner, which publishes while it waits"
        actor = subprocess.run([sys.executable, "-m", "zenrl", "actor", "--connect", hub, "--run-id", "routed",
                                "--wait", "60"], capture_output=True, text=True, timeout=120)
        out, _ = learner.communicate(timeout=60)
        deadline = time.monotonic() + 60
        while "actor" not in roles and time.monotonic() < deadline:
            time.sleep(0.05)
        watcher.send_signal(signal.SIGINT)
        watcher.wait(timeout=60)
    finally:
        for process in (router, learner, watcher):
            if process is not None and process.poll() is None:
                process.terminate()
        router.wait(timeout=10)
    assert actor.returncode == 0 and learner.returncode == 0, out + actor.stderr
    assert json.loads((run_dir / "summary.json").read_text())["env_steps"] >= 60_000
    assert {"learner", "actor"} <= set(roles)
    assert router.returncode == 0  # SIGTERM stops the router cleanly


@pytest.mark.slow
def test_children_stop_by_themselves_when_their_supervisor_is_killed(tmp_path):
    run_dir = tmp_path / "run"
    training, endpoint = start_training(run_dir, "orphans", "--steps", "50000000")
    try:
        seen = wait_for_metrics(endpoint, "orphans", lambda m: {("actor", "0"), ("learner", "0")} <= set(m))
        children = [m.pid for m in seen.values()]
        training.kill()  # SIGKILL: the supervisor gets no chance to clean up
        training.wait(timeout=10)
        left = survivors(children, timeout_s=20)
    finally:
        training.kill()
    assert not left, "a child outlived its supervisor"
    summary = json.loads((run_dir / "summary.json").read_text())  # the learner still wrote its summary
    assert summary["stopped_by"] == "supervisor gone"
    torch.load(run_dir / "checkpoint.pt", weights_only=True)
