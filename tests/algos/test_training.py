"""Whole training runs: they must learn, and the run directory must hold what it promises."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from tests.helpers import ACROBOT, make_chunk
from zenrl.algos import get_algorithm
from zenrl.cli.commands import main
from zenrl.launch.train import train


def test_processes_mode_two_actors_over_tcp_both_deliver_and_follow_new_weights(tmp_path):
    cfg = get_algorithm("ppo").config(mode="processes", actors=2, seed=3, steps=40_000, eval_episodes=5,
                                      run_dir=str(tmp_path), progress_every=0)
    summary = train(cfg)
    assert summary["mode"] == "processes" and summary["actors"] == 2
    assert set(summary["actors_seen"]) == {"0", "1"}
    for actor in summary["actors_seen"].values():
        assert actor["chunks"] >= 3
        assert actor["last_policy_version"] >= 2  # each actor moved past the initial weights more than once
    assert summary["env_steps"] >= 40_000
    endpoint = (tmp_path / "endpoint.txt").read_text().strip()
    assert endpoint.startswith("tcp/127.0.0.1:")


@pytest.mark.parametrize("flag, value, message", [
    ("--actor-lr", "-0.1", "--actor-lr must be in (0, 1]"),
    ("--actor-lr", "3e38", "--actor-lr must be in (0, 1]"),
    ("--gamma", "1.5", "--gamma must be in (0, 1]"),
    ("--gamma", "0", "--gamma must be in (0, 1]"),
    ("--clip-eps", "0", "--clip-eps must be in (0, 1)"),
    ("--envs-per-actor", "0", "--envs-per-actor must be > 0"),
    ("--hidden", "64,x", "--hidden"),
    ("--minibatch-size", "999999", "--minibatch-size"),
    ("--listen", "tcp/127.0.0.1:0", "--listen tcp/127.0.0.1:0: the port must be a number from 1 to 65535"),
    ("--listen", "tcp/127.0.0.1:99999", "the port must be a number from 1 to 65535"),
])
def test_bad_settings_are_refused_before_anything_starts(tmp_path, capsys, flag, value, message):
    run_dir = tmp_path / "run"
    code = main(["train", "--algo", "ppo", flag, value, "--run-dir", str(run_dir)])
    assert code == 2
    assert message in capsys.readouterr().err
    assert not run_dir.exists()


@pytest.mark.parametrize("name", [" ", "run ", " run"])
def test_a_blank_run_dir_or_one_ending_in_a_space_is_refused(tmp_path, capsys, monkeypatch, name):
    monkeypatch.chdir(tmp_path)
    assert main(["train", "--algo", "ppo", "--run-dir", name, "--mode", "inprocess"]) == 2
    assert "begins or ends with a space, or is blank" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_dqn_flags_are_its_own(tmp_path, capsys):
    assert main(["train", "--algo", "dqn", "--eps-end", "1.5", "--run-dir", str(tmp_path / "r")]) == 2
    assert "--eps-end must be in [0, 1]" in capsys.readouterr().err
    assert main(["train", "--algo", "dqn", "--clip-eps", "0.2"]) == 2  # a PPO flag is not a DQN flag
    assert "--clip-eps is a setting of ppo, not of dqn" in capsys.readouterr().err


@pytest.mark.parametrize("anneal, expected", [(True, [37 / 48e3, 25 / 48e3, 13 / 48e3, 1 / 48e3, 0.0]),
                                             (False, [1e-3] * 5)])
def test_dqn_learning_rate_falls_linearly_to_zero_over_the_budgets_gradient_steps(anneal, expected):
    # 48 env steps, replay ratio 1, no warm-up: 48 gradient steps, step k at lr (1 - k / 48). Each update
    # pays a chunk's 12 steps and reports its last step's rate: k = 11, 23, 35, 47, then past the budget.
    cfg = get_algorithm("dqn").config(steps=48, lr=1e-3, anneal_lr=anneal, learning_starts=0, batch_size=4,
                                      broadcast_every=12)
    learner = get_algorithm("dqn").make_updater(cfg, ACROBOT)
    used = []
    for seq in range(5):  # 12 env steps a chunk
        learner.observe(make_chunk(steps=4, envs=3, seed=seq, seq=seq), version=0)
        before = [p.clone() for p in learner.policy.parameters()]
        metrics = learner.update()
        assert metrics["lr"] == learner.optimizer.param_groups[0]["lr"]
        used.append(metrics["lr"])
        moved = any(not torch.equal(a, b) for a, b in zip(before, learner.policy.parameters()))
        assert moved == (metrics["lr"] > 0)  # the schedule is what the optimiser steps with
    assert used == pytest.approx(expected)
    assert learner.gradient_steps == 60


def episode_chunk(seq: int, seed: int):
    """12 env steps (4 steps of 3 envs) in which every env's episode starts and ends, each with its own
    rewards (so that a REINFORCE batch of them carries a policy gradient)."""
    rng = np.random.default_rng(seed)
    done = np.zeros((4, 3), dtype=bool)
    done[-1] = True
    return make_chunk(steps=4, envs=3, seed=seed, seq=seq, policy_version=seq, truncate_at=None, terminate_at=None,
                      terminated=done, rewards=rng.normal(size=(4, 3)).astype(np.float32),
                      episode_steps=np.zeros(3, np.int64))


@pytest.mark.parametrize("algo", ["ac", "ppo", "reinforce"])
@pytest.mark.parametrize("anneal", [True, False])
def test_on_policy_learning_rates_fall_linearly_over_the_env_steps_learned_from(algo, anneal):
    # 48 env steps of budget, 12 in each update's batch: the updates after 0, 12, 24 and 36 env steps take
    # 1, 3/4, 1/2 and 1/4 of each network's rate with --anneal-lr, and a fifth one, past the budget, 0.
    rates = {"actor_lr": 1e-3, "critic_lr": 3e-3}
    batch = {"ac": {"batch_steps": 12}, "ppo": {"batch_steps": 12, "minibatch_size": 12},
             "reinforce": {"episodes_per_update": 3, "baseline": "value"}}[algo]
    cfg = get_algorithm(algo).config(steps=48, envs_per_actor=3, chunk_steps=4, anneal_lr=anneal, max_policy_lag=10,
                                     **rates, **batch).validate()
    learner = get_algorithm(algo).make_updater(cfg, ACROBOT)
    optimizers = [learner.actor_optimizer, learner.critic_optimizer] if algo == "ac" else [learner.optimizer]
    used = []
    for seq in range(5):
        learner.observe(episode_chunk(seq, seed=seq), version=seq)
        assert learner.ready()
        before = [p.clone() for p in learner.policy.parameters()]
        metrics = learner.update()
        groups = [group["lr"] for optimizer in optimizers for group in optimizer.param_groups]
        assert groups == pytest.approx([rate * groups[0] / rates["actor_lr"] for rate in rates.values()])
        assert metrics["actor_lr"] == groups[0]
        used.append(groups[0])
        moved = any(not torch.equal(a, b) for a, b in zip(before, learner.policy.parameters()))
        assert moved == (groups[0] > 0)  # the schedule is what the optimisers step with
    assert used == pytest.approx([1e-3 * left for left in ((1, 0.75, 0.5, 0.25, 0) if anneal else (1,) * 5)])
    # a resumed learner goes on along the schedule where the checkpoint left it
    resumed = get_algorithm(algo).make_updater(cfg, ACROBOT)
    resumed.load_state_dict(learner.state_dict())
    assert resumed.env_steps_learned == 60
