"""Separate roles on several machines: each connects with its own settings, and impossible ones are
refused at start."""
from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest

from tests.helpers import free_endpoint
from tests.launch.test_roles import credentials
from zenrl.cli.commands import main


@pytest.mark.slow
def test_an_authenticated_actor_connects_with_its_own_zenoh_config(tmp_path):
    """The learner's config file is at a path the actor's machine does not have; the actor has its own."""
    (tmp_path / "learner-machine").mkdir()
    (tmp_path / "actor-machine").mkdir()
    dictionary = tmp_path / "learner-machine" / "users.txt"
    dictionary.write_text("actor:correct-horse\n")
    learner_config = credentials(tmp_path / "learner-machine" / "zenoh.json5", dictionary)
    actor_config = credentials(tmp_path / "actor-machine" / "zenoh.json5", dictionary)
    endpoint, run_dir = free_endpoint(), tmp_path / "run"
    learner = subprocess.Popen([sys.executable, "-m", "zenrl", "learner", "--listen", endpoint, "--run-id", "own",
                                "--algo", "ppo", "--steps", "20000", "--eval-episodes", "2", "--progress-every", "0",
                                "--run-dir", str(run_dir), "--zenoh-config", learner_config],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 60
        while not (run_dir / "metrics.csv").exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        # What the actor's machine would lack: the learner's own file (the learner has read it already).
        (tmp_path / "learner-machine" / "zenoh.json5").rename(tmp_path / "learner-machine" / "moved.json5")
        actor = subprocess.run([sys.executable, "-m", "zenrl", "actor", "--connect", endpoint, "--run-id", "own",
                                "--actor-id", "3", "--wait", "60", "--zenoh-config", actor_config],
                               capture_output=True, text=True, timeout=120)
        out, _ = learner.communicate(timeout=60)
    finally:
        learner.kill()
    assert actor.returncode == 0, actor.stderr
    assert learner.returncode == 0, out
    summary = json.loads((run_dir / "summary.json").read_text())
    assert set(summary["actors_seen"]) == {"3"} and summary["env_steps"] >= 20_000


@pytest.mark.slow
def test_watch_record_and_actor_give_up_at_their_deadline_when_nothing_listens(tmp_path, capsys, monkeypatch):
    import zenrl.launch.watch as watch_module
    endpoint = free_endpoint()
    monkeypatch.setattr(watch_module, "CONNECT_WAIT_S", 1.5)  # the deadline when no --duration is given
    for command in (["watch", "x", "--connect", endpoint], ["watch", "x", "--connect", endpoint, "--duration", "2"],
                    ["record", "x", "--connect", endpoint, "--out", str(tmp_path / "m.csv"), "--duration", "2"],
                    ["actor", "--connect", endpoint, "--run-id", "x", "--wait", "2"]):
        started = time.monotonic()
        assert main(command) == 2, command
        took = time.monotonic() - started
        err = capsys.readouterr().err
        assert f"could not reach {endpoint} within" in err and "credentials" in err, (command, err)
        assert took < 6, (command, took)
    assert not (tmp_path / "m.csv").exists()
