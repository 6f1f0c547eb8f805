"""--quiet and quiet=True: nothing on stdout, only errors and warnings on stderr, in every mode and role."""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import time

import pytest

from tests.helpers import free_endpoint
from zenrl.cli.commands import main

QUICK = ["--steps", "4096", "--eval-episodes", "1"]


def zenrl_command(*argv: str, timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "zenrl", *argv], capture_output=True, text=True, timeout=timeout)


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["inprocess", "processes"])
def test_a_quiet_training_and_its_resume_print_nothing(tmp_path, mode):
    run_dir = str(tmp_path / "run")
    trained = zenrl_command("train", "--quiet", "--mode", mode, *QUICK, "--run-dir", run_dir)
    assert trained.returncode == 0, trained.stderr
    assert (trained.stdout, trained.stderr) == ("", "")
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["env_steps"] >= 4096
    resumed = zenrl_command("train", "--quiet", "--resume", run_dir, "--steps", "8192")
    assert resumed.returncode == 0, resumed.stderr
    assert (resumed.stdout, resumed.stderr) == ("", "")
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["env_steps"] >= 8192
    as_json = zenrl_command("train", "--quiet", "--json", "--resume", run_dir, "--steps", "12288")
    assert json.loads(as_json.stdout)["env_steps"] >= 12288 and as_json.stderr == ""
    again = zenrl_command("train", "--quiet", "--resume", run_dir)  # finished: refused, in one line
    assert again.returncode == 2 and again.stdout == ""
    assert again.stderr.count("\n") == 1 and "has already finished" in again.stderr


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["inprocess", "processes"])
def test_quiet_true_in_the_api_prints_nothing(tmp_path, mode):
    script = tmp_path / "quiet.py"
    script.write_text(textwrap.dedent(f"""
        import zenrl
        run = zenrl.train("ppo", quiet=True, mode={mode!r}, steps=4096, eval_episodes=1,
                          run_dir={str(tmp_path / 'run')!r})
        run = zenrl.train(resume=run.run_dir, quiet=True, steps=8192)
        assert run.summary["env_steps"] >= 8192
    """))
    result = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=180)
    assert result.returncode == 0, result.stderr
    assert (result.stdout, result.stderr) == ("", "")


@pytest.mark.slow
def test_a_quiet_learner_and_actor_print_nothing_and_a_quiet_actor_still_says_why_it_gives_up(tmp_path, capsys):
    endpoint = free_endpoint()
    assert main(["actor", "--quiet", "--connect", endpoint, "--run-id", "x", "--wait", "2"]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.count("\n") == 1
    assert captured.err.startswith("zenrl: error:") and f"could not reach {endpoint}" in captured.err

    run_dir = tmp_path / "run"
    learner = subprocess.Popen([sys.executable, "-m", "zenrl", "learner", "--quiet", "--listen", endpoint,
                                "--run-id", "quiet", *QUICK, "--run-dir", str(run_dir)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while not (run_dir / "metrics.csv").exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        actor = zenrl_command("actor", "--quiet", "--connect", endpoint, "--run-id", "quiet", "--wait", "60")
        out, err = learner.communicate(timeout=60)
    finally:
        learner.kill()
    assert actor.returncode == 0 and learner.returncode == 0, (actor.stderr, err)
    assert (actor.stdout, actor.stderr, out, err) == ("", "", "", "")
    assert json.loads((run_dir / "summary.json").read_text())["env_steps"] >= 4096
