"""An env id registered in the caller's process (a notebook's, a script's) trains where the run's work
happens in fresh interpreters: processes mode's learner and actors, and a grid's pool workers. A string
entry point travels with the registration; a class defined in ``__main__`` cannot, and is refused
before any process starts, saying how to make it work."""
from __future__ import annotations

import os

import pytest

import zenrl
from tests.actors.test_env_registration import ACROBOT, TINY
from zenrl.actors.envs import REGISTRATIONS_VAR


@pytest.mark.slow
def test_an_env_registered_here_with_a_string_entry_point_trains_in_processes_mode(registered, tmp_path):
    env_id = registered("ZenrlTestAcrobotCopy-v1", ACROBOT)
    run = zenrl.train(mode="processes", env_id=env_id, run_dir=str(tmp_path / "run"), **TINY)
    assert run.config["env_id"] == env_id
    assert run.summary["env_steps"] >= 4096 and run.summary["eval_episodes"] == 1
    assert REGISTRATIONS_VAR not in os.environ  # passed to that run's children only


@pytest.mark.slow
def test_a_grids_pool_workers_know_an_env_registered_here(registered, tmp_path):
    env_id = registered("ZenrlTestAcrobotGrid-v1", ACROBOT)
    table, runs = zenrl.compare(["ppo"], seeds=1, out=tmp_path / "grid", env_id=env_id, steps=4096, eval_episodes=1,
                                stop_when_solved=False)
    assert len(runs) == 1 and runs[0].config["env_id"] == env_id
    assert runs[0].summary["env_steps"] >= 4096 and list(table["setting"]) == ["ppo"]
