"""An env id registered in the caller's process (a notebook's, a script's) trains where the run's work
happens in fresh interpreters: processes mode's learner and actors, and a grid's pool workers. A string
entry point travels with the registration; a class defined in ``__main__`` cannot, and is refused
before any process starts, saying how to make it work."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from gymnasium.envs.classic_control.acrobot import AcrobotEnv

import zenrl
from zenrl.actors.envs import REGISTRATIONS_VAR, portable_spec, registered_for_children

ACROBOT = "gymnasium.envs.classic_control.acrobot:AcrobotEnv"
TINY = {"algo": "ppo", "steps": 4096, "eval_episodes": 1, "progress_every": 0}


class MainAcrobot(AcrobotEnv):
    """An env class as a notebook cell or a script defines it."""


MainAcrobot.__module__ = "__main__"


@pytest.mark.parametrize("entry_point", [MainAcrobot, lambda **kwargs: AcrobotEnv(**kwargs)],
                         ids=["class-in-main", "lambda"])
def test_an_entry_point_children_cannot_import_is_refused_before_any_process_starts(
        registered, entry_point, tmp_path, monkeypatch):
    env_id = registered("ZenrlTestAcrobotMain-v1", entry_point)
    monkeypatch.setattr("zenrl.launch.child_process.start_interpreter",
                        lambda *args, **kwargs: pytest.fail("started a process"))
    with pytest.raises(zenrl.ConfigError) as refused:
        zenrl.train(mode="processes", env_id=env_id, run_dir=str(tmp_path / "run"), **TINY)
    message = str(refused.value)
    assert "\n" not in message and env_id in message
    assert "entry_point='yourmodule:YourEnv'" in message and "mode='inprocess'" in message
    assert not (tmp_path / "run").exists()
    # in-process, nothing needs to import it
    run = zenrl.train(mode="inprocess", env_id=env_id, run_dir=str(tmp_path / "here"), **TINY)
    assert run.summary["env_steps"] >= 4096


def test_a_class_entry_point_that_its_module_exports_travels_as_its_import_path(registered):
    env_id = registered("ZenrlTestAcrobotClass-v1", AcrobotEnv)
    spec = json.loads(portable_spec(env_id))
    assert spec["entry_point"] == ACROBOT and spec["max_episode_steps"] == 500
    # a fresh interpreter given this process's environment registers it and makes the env
    script = (f"import gymnasium as gym\nfrom zenrl.actors.envs import register_passed_envs\n"
              f"assert register_passed_envs() == [{env_id!r}]\nprint(gym.make({env_id!r}).spec.max_episode_steps)")
    with registered_for_children(env_id):
        result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split()[-1] == "500"
    assert REGISTRATIONS_VAR not in os.environ
