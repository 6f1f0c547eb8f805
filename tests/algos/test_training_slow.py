"""Whole training runs: they must learn, and the run directory must hold what it promises."""
from __future__ import annotations

import json

import pandas as pd
import pytest
import torch

from zenrl.algos import get_algorithm
from zenrl.launch.train import train

SUMMARY_KEYS = {"algo", "env_id", "seed", "mode", "actors", "env_steps", "updates", "wall_s", "env_steps_per_s",
                "solved", "solved_wall_s", "solved_env_steps", "eval_mean", "eval_std", "eval_episodes",
                "dropped_chunks"}


EVAL_FLOOR = -110.0  # a margin below the -100 that defines solving; random play is -500


# The most env steps any of seeds 0-4 needed to solve with the defaults, in-process, over two measurements
# whose floating point differed only in how the normalizer divides (x / sqrt(v) against x * rsqrt(v)).
# That alone moved the actor-critic's seed 0 from 665,088 steps to 120,064: the margin has to cover the
# paths another platform's arithmetic may take, so each entry is the slower of the two.
# DQN's entry is one measurement, since its learning rate began to fall over the budget, and so is PPO's,
# since its batch became 2,048 steps in minibatches of 512 at a learning rate of 2e-3 (seed 4: 139,264), and
# REINFORCE's, since it steps 64 environments per actor at a rate of 5e-3 that falls over the budget.
SLOWEST_SEED_STEPS = {"ppo": 139_264, "dqn": 23_040, "reinforce": 286_720, "ac": 665_088}


def budget(algo: str) -> int:
    """1.4 times the slowest seed's need: in-process runs are reproducible, so the margin is for
    other platforms and library versions, whose floating point may take another path."""
    return int(1.4 * SLOWEST_SEED_STEPS[algo])


@pytest.mark.slow
def test_inprocess_ppo_solves_acrobot_within_budget(tmp_path):
    # Seed 0 solves at 77,824 env steps. Like a default run, it trains on to the end of its budget, and
    # the trained policy is evaluated (-81.5).
    cfg = get_algorithm("ppo").config(mode="inprocess", seed=0, steps=budget("ppo"), run_dir=str(tmp_path),
                                      progress_every=0)
    summary = train(cfg)
    assert summary["solved"] and summary["solved_env_steps"] <= budget("ppo"), _short(summary)
    assert summary["eval_mean"] >= EVAL_FLOOR, _short(summary)

    assert SUMMARY_KEYS <= set(summary)
    assert json.loads((tmp_path / "summary.json").read_text()) == summary
    config = json.loads((tmp_path / "config.json").read_text())
    assert config["algo"] == "ppo" and config["seed"] == 0 and config["clip_eps"] == 0.2
    metrics = pd.read_csv(tmp_path / "metrics.csv")
    episodes, updates = metrics[metrics.kind == "episode"], metrics[metrics.kind == "update"]
    assert len(episodes) == summary["episodes"] and len(updates) == summary["updates"]
    assert updates["loss_policy"].notna().all() and updates["approx_kl"].notna().all()
    checkpoint = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    assert checkpoint["algo"] == "ppo" and checkpoint["counters"]["env_steps"] == summary["env_steps"]
    policy = get_algorithm("ppo").make_policy(cfg, 6, 3)
    policy.load_state_dict(checkpoint["policy"])


@pytest.mark.slow
@pytest.mark.parametrize("algo, steps", [("ppo", 20_000), ("dqn", 2_000), ("reinforce", 80_000), ("ac", 20_000)])
def test_an_inprocess_run_is_reproducible_from_its_seed(tmp_path, algo, steps):
    """In-process runs go in lockstep, so thread timing cannot change what the learner sees:
    the same seed gives the same updates, episodes and evaluation."""
    histories, summaries = [], []
    for attempt in ("a", "b"):
        cfg = get_algorithm(algo).config(mode="inprocess", seed=5, steps=steps, eval_episodes=5,
                                         run_dir=str(tmp_path / attempt), progress_every=0)
        summaries.append(train(cfg))
        histories.append(pd.read_csv(tmp_path / attempt / "metrics.csv").drop(columns="wall_s"))
    assert summaries[0]["updates"] > 0 and len(histories[0]) > summaries[0]["updates"]
    pd.testing.assert_frame_equal(histories[0], histories[1])
    assert summaries[0]["eval_mean"] == summaries[1]["eval_mean"]


@pytest.mark.slow
@pytest.mark.parametrize("algo, seed", [
    ("dqn", 4),  # solves at 19,232 env steps, evaluates at -81.6
    ("reinforce", 0),  # solves at 227,328 env steps, evaluates at -79.6
    ("ac", 2),  # solves at 140,032 env steps, evaluates at -87.9
])
def test_inprocess_run_learns_to_solve(tmp_path, algo, seed):
    """A fixed-seed run with the defaults solves within budget, and its greedy policy evaluates at
    -110 or better over 100 fresh episodes. The run keeps its default --steps, because DQN's learning
    rate falls over them, and stops when solved; the budget bounds the step at which that happened."""
    cfg = get_algorithm(algo).config(mode="inprocess", seed=seed, stop_when_solved=True, run_dir=str(tmp_path),
                                     progress_every=0)
    summary = train(cfg)
    assert summary["solved"] and summary["solved_env_steps"] <= budget(algo), _short(summary)
    assert summary["eval_mean"] >= EVAL_FLOOR, _short(summary)


# In-process with four actors, seeds 0-4: the most env steps any seed needed to solve. A batch takes an
# equal share from each actor, so the actor-critic's and REINFORCE's are four times their one-actor size
# and they need more steps.
SLOWEST_SEED_STEPS_FOUR_ACTORS = {"ppo": 129_024, "ac": 515_584, "reinforce": 700_416}


@pytest.mark.slow
@pytest.mark.parametrize("algo, seed", [
    ("ppo", 2),  # solves at 120,832 env steps, evaluates at -82.9
    ("ac", 2),  # solves at 375,040 env steps, evaluates at -84.7
    ("reinforce", 3),  # solves at 526,336 env steps, evaluates at -84.7
])
def test_inprocess_run_with_four_actors_learns_to_solve(tmp_path, algo, seed):
    """Four actor loops in lockstep (reproducible), every other setting at its default."""
    cfg = get_algorithm(algo).config(mode="inprocess", actors=4, seed=seed, stop_when_solved=True,
                                     run_dir=str(tmp_path), progress_every=0)
    summary = train(cfg)
    assert summary["solved"] and summary["solved_env_steps"] <= 1.4 * SLOWEST_SEED_STEPS_FOUR_ACTORS[algo], \
        _short(summary)
    assert summary["eval_mean"] >= EVAL_FLOOR and summary["dropped_chunks"] == 0, _short(summary)
    assert summary["env_steps"] == summary["solved_env_steps"], _short(summary)  # no actor acted past the solve
    assert sorted(summary["actors_seen"]) == ["0", "1", "2", "3"], summary["actors_seen"]


def _short(summary: dict) -> dict:
    """The fields that say how a run went, for an assertion message pytest does not cut."""
    return {k: summary.get(k) for k in ("algo", "seed", "env_steps", "solved", "solved_env_steps", "eval_mean",
                                        "wall_s", "rejected", "dropped_chunks")}


@pytest.mark.slow
def test_separate_learner_and_actor_commands_train_together(tmp_path):
    """The two-machine path on one machine: `zenrl learner` and `zenrl actor` as separate processes;
    the actor is given only the endpoint and the run id and takes everything else from the learner."""
    import subprocess
    import sys
    import time

    from tests.helpers import free_endpoint

    endpoint = free_endpoint()
    run_dir = tmp_path / "run"
    actor = subprocess.Popen([sys.executable, "-m", "zenrl", "actor", "--connect", endpoint, "--run-id", "roles",
                              "--actor-id", "7", "--wait", "60"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True)
    time.sleep(2)  # the actor starts first and waits for its learner
    learner = subprocess.Popen([sys.executable, "-m", "zenrl", "learner", "--listen", endpoint, "--run-id", "roles",
                                "--algo", "ppo", "--steps", "20000", "--eval-episodes", "2", "--progress-every", "0",
                                "--run-dir", str(run_dir)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    _, actor_err = actor.communicate(timeout=120)
    out, _ = learner.communicate(timeout=60)
    assert actor.returncode == 0, actor_err
    assert learner.returncode == 0, out
    summary = json.loads((run_dir / "summary.json").read_text())
    assert set(summary["actors_seen"]) == {"7"} and summary["env_steps"] >= 20_000
    assert summary["actors_seen"]["7"]["last_policy_version"] >= 2
