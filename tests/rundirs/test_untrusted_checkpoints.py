"""A checkpoint is trusted only as far as it is checked, and checked before anything is built from it:
its config as ``zenrl train`` checks one, its counters' types and ranges, and every tensor's shape,
dtype and finiteness against what that config makes; nothing pickled in it is ever loaded. zenrl.load,
``zenrl eval`` and a resume go through the same checks; each refusal is one line naming the file."""
from __future__ import annotations

import copy
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

import zenrl
from zenrl.algos import ALGORITHMS
from zenrl.cli.commands import main
from zenrl.learner.checkpoints import load_checkpoint
from zenrl.learner.run_files import RunFileError


def tamper(checkpoint: dict, change) -> dict:
    crafted = copy.deepcopy(checkpoint)
    change(crafted)
    return crafted


def set_in(path: tuple, value):
    def change(checkpoint: dict) -> None:
        target = checkpoint
        for key in path[:-1]:
            target = target[key]
        target[path[-1]] = value
    return change


def fill_nan(name: str):
    return lambda checkpoint: checkpoint["policy"][name].fill_(float("nan"))


CRAFTED = {  # what the checkpoint holds instead -> what the refusal says
    "config gamma=7, steps=-5, seed=-3": (lambda c: c["config"].update(gamma=7, steps=-5, seed=-3),
                                          "its config: --seed must be in [0, 4294967295], got -3"),
    "config gamma=7": (set_in(("config", "gamma"), 7), "its config: --gamma must be in (0, 1], got 7"),
    "config steps=-5": (set_in(("config", "steps"), -5), "its config: --steps must be > 0, got -5"),
    "config hidden=4096,4096,4096": (set_in(("config", "hidden"), "4096,4096,4096"),
                                     "its config: --hidden 4096,4096,4096 is more than an actor accepts"),
    "config of an unknown algorithm": (lambda c: (c["config"].update(algo="sarsa"), c.update(algo="sarsa")),
                                       "its config: --algo 'sarsa': choose one of"),
    "an empty learner": (set_in(("learner",), {}), "does not fit its own config (learner lacks policy)"),
    "counters.env_steps='lots'": (set_in(("counters", "env_steps"), "lots"),
                                  "counters.env_steps is 'lots', not a count"),
    "counters.env_steps=-1": (set_in(("counters", "env_steps"), -1), "counters.env_steps is -1, not a count"),
    "a counter no run keeps": (set_in(("counters", "start"), 0.0), "its counters hold start, which no run counts"),
    "wall_s=inf": (set_in(("wall_s",), float("inf")), "its wall_s is inf, not a time in seconds"),
    "a returns list of strings": (set_in(("recent_returns",), ["x"]),
                                  "recent_returns are not a list of at most 100 finite"),
    "a torch_rng of another shape": (set_in(("torch_rng",), torch.zeros(3, dtype=torch.uint8)),
                                     "its torch_rng is not torch's generator state"),
    "a huge env_steps_learned": (set_in(("learner", "env_steps_learned"), 10**400),
                                 "learner.env_steps_learned is 1000"),
    "a learner of before env_steps_learned": (lambda c: c["learner"].pop("env_steps_learned"),
                                              "learner lacks env_steps_learned, which this version of zenrl counts"),
    "a NaN weight": (fill_nan("logits_net.0.weight"),
                     "does not fit its own config (policy.logits_net.0.weight holds NaN or infinite values)"),
    "a weight of another shape": (set_in(("policy", "logits_net.0.weight"), torch.zeros(4096, 6)),
                                  "policy.logits_net.0.weight is a 4096x6 float32 tensor where the config makes "
                                  "64x6 float32"),
    "a weight of another dtype": (set_in(("policy", "logits_net.0.weight"), torch.zeros(64, 6, dtype=torch.float64)),
                                  "is a 64x6 float64 tensor where the config makes 64x6 float32"),
    "a learner weight that is not a tensor": (set_in(("learner", "critic", "net.0.bias"), [0.0] * 64),
                                              "learner.critic.net.0.bias is a list, not a tensor"),
    "an optimiser moment of another shape": (set_in(("learner", "optimizer", "state", 0, "exp_avg"), torch.zeros(9)),
                                             "learner.optimizer.state[0].exp_avg is a 9 float32 tensor where the "
                                             "config's parameter makes 64x6"),
    "an optimiser lr that is not a number": (set_in(("learner", "optimizer", "param_groups", 0, "lr"), "fast"),
                                             "learner.optimizer.param_groups[0].lr is 'fast', not a finite number"),
    "an optimiser over other parameters": (set_in(("learner", "optimizer", "param_groups", 0, "params"), [0, 1]),
                                           "param_groups[0] is not over the config's network's parameters"),
    # finite, but the next step (or the first action) would overflow the weights
    "a negative Adam second moment": (set_in(("learner", "optimizer", "state", 0, "exp_avg_sq"), -torch.ones(64, 6)),
                                      "learner.optimizer.state[0].exp_avg_sq holds negative values"),
    "an optimiser lr of 3e38": (set_in(("learner", "optimizer", "param_groups", 0, "lr"), 3e38),
                                "learner.optimizer.param_groups[0].lr is 3e+38, not a finite number >= 0 and <= 1"),
    "a negative normalizer variance": (set_in(("policy", "normalizer.var"), -torch.ones(6)),
                                       "policy.normalizer.var holds values outside [0, inf]"),
    "a normalizer inv_std of 0": (set_in(("policy", "normalizer.inv_std"), torch.zeros(6)),
                                  "policy.normalizer.inv_std holds values outside"),
    # counters that cannot be together, and returns the env never gives: the summary would repeat them
    "a solve in a run that never solved": (lambda c: c["counters"].update(solved_env_steps=1, solved_wall_s=0.1),
                                           "counters.solved_env_steps is 1: a run solves once 100 episodes"),
    "half a solve": (set_in(("counters", "solved_env_steps"), 2000),
                     "one of solved_env_steps and solved_wall_s without the other"),
    "a solve after the run's wall time": (lambda c: c["counters"].update(episodes=150, solved_env_steps=2000,
                                                                          solved_wall_s=1e6),
                                          "counters.solved_wall_s is 1e+06, later than its wall_s"),
    "a solve beyond the env steps seen": (lambda c: c["counters"].update(episodes=150, solved_env_steps=10**9,
                                                                          solved_wall_s=0.01),
                                          "counters.solved_env_steps is 1000000000: a run solves once"),
    "more episodes than env steps": (set_in(("counters", "episodes"), 10**9), "1000000000 episodes in 4096 env steps"),
    "a million recent returns": (set_in(("recent_returns",), list(range(10**6))),
                                 "recent_returns are not a list of at most 100 finite numbers"),
    "fewer episodes than recent returns": (set_in(("recent_returns",), [-300.0] * 3),
                                           "count 0 episodes, fewer than its 3 recent returns"),
    "a return above what the env gives": (lambda c: (c.update(recent_returns=[-300.0, 5.0]),
                                                     c["counters"].update(episodes=2)),
                                          "recent_returns hold 5, outside [-500, 0], the returns Acrobot-v1 gives"),
    "a return below what the env gives": (lambda c: (c.update(recent_returns=[-501.0]),
                                                     c["counters"].update(episodes=1)),
                                          "recent_returns hold -501, outside [-500, 0]"),
    "a full window at the threshold without a solve": (
        lambda c: (c.update(recent_returns=[-50.0] * 100), c["counters"].update(episodes=100)),
        "its last 100 returns reach Acrobot-v1's threshold -100, yet its counters say it never solved"),
}


@pytest.fixture(scope="module")
def genuine(finished_runs) -> dict:
    return torch.load(finished_runs["ppo"] / "checkpoint.pt", weights_only=True)


@pytest.fixture
def no_real_build(monkeypatch) -> list[str]:
    """Records every learner built on a real device (not the meta device, which allocates nothing)."""
    built = []
    for name, algorithm in list(ALGORITHMS.items()):
        def make_updater(cfg, env, _make=algorithm.make_updater):
            if torch.empty(0).device.type != "meta":
                built.append(cfg.algo)
            return _make(cfg, env)
        monkeypatch.setitem(ALGORITHMS, name, algorithm._replace(make_updater=make_updater))
    return built


@pytest.mark.parametrize("what", list(CRAFTED))
def test_a_crafted_checkpoint_is_refused_in_one_line_before_anything_is_built(genuine, tmp_path, what,
                                                                             no_real_build, capsys):
    change, expected = CRAFTED[what]
    path = tmp_path / "checkpoint.pt"
    torch.save(tamper(genuine, change), path)
    with pytest.raises(RunFileError) as raised:
        zenrl.load(path)
    message = str(raised.value)
    assert message.startswith(f"{path}: ") and expected in message and "\n" not in message, message
    assert no_real_build == [], "a learner was built before the checkpoint was refused"
    assert main(["eval", str(path), "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert err == f"zenrl: error: {message}\n"


def test_a_huge_network_in_a_checkpoint_is_never_built(genuine, tmp_path, no_real_build):
    """The issue's case: hidden=4096,4096,4096 with weights to match would take hundreds of MB to build."""
    crafted = tamper(genuine, set_in(("config", "hidden"), "4096,4096,4096"))
    crafted["policy"]["logits_net.2.weight"] = torch.zeros(1, 1).expand(4096, 4096)  # tiny on disk and here
    torch.save(crafted, tmp_path / "checkpoint.pt")
    with pytest.raises(RunFileError, match="more than an actor accepts"):
        zenrl.load(tmp_path / "checkpoint.pt")
    assert no_real_build == []


@pytest.mark.parametrize("algo", ["ppo", "dqn"])
def test_a_genuine_checkpoint_loads_and_acts(finished_runs, algo):
    agent = zenrl.load(finished_runs[algo])
    assert agent.algo == algo and agent.predict([1.0, 0.0, 1.0, 0.0, 0.0, 0.0]) in (0, 1, 2)


def test_a_dqn_learners_own_counters_are_checked(finished_runs, tmp_path):
    checkpoint = torch.load(finished_runs["dqn"] / "checkpoint.pt", weights_only=True)
    for change, expected in ((set_in(("learner", "owed_updates"), "x"), "learner.owed_updates is 'x'"),
                             (set_in(("learner", "gradient_steps"), -4), "learner.gradient_steps is -4, not a count"),
                             (set_in(("learner", "replay_rng", "state"), 5),
                              "learner.replay_rng.state is an int, not a dict")):
        torch.save(tamper(checkpoint, change), tmp_path / "checkpoint.pt")
        with pytest.raises(RunFileError, match=re.escape(expected)):
            zenrl.load(tmp_path / "checkpoint.pt")


@pytest.mark.parametrize("algo, name, value, expected", [
    ("ppo", "env_steps_learned", 10**400, "learner.env_steps_learned is 1000"),  # overflows a float
    ("ppo", "env_steps_learned", 10**13, "learner.env_steps_learned is 10000000000000, not a count"),
    ("ppo", "env_steps_learned", 10**9, "learner.env_steps_learned is 1000000000, more than the run's 4096"),
    ("dqn", "gradient_steps", 10**30, "learner.gradient_steps is 1000000000000000000000000000000, not a count"),
    ("dqn", "owed_updates", -1e300, "learner.owed_updates is -1e+300, not a count"),
])
def test_a_learners_counters_out_of_range_are_refused(finished_runs, tmp_path, algo, name, value, expected):
    """The counters a learning-rate schedule divides by are bounded, as a run's own counters are."""
    checkpoint = torch.load(finished_runs[algo] / "checkpoint.pt", weights_only=True)
    torch.save(tamper(checkpoint, set_in(("learner", name), value)), tmp_path / "checkpoint.pt")
    with pytest.raises(RunFileError, match=re.escape(expected)):
        zenrl.load(tmp_path / "checkpoint.pt")


@pytest.mark.parametrize("what, expected", [
    ("counters.env_steps='lots'", "checkpoint.pt: counters.env_steps is 'lots', not a count"),
    ("an empty learner", "checkpoint.pt does not fit config.json (learner lacks policy)"),
    ("a huge env_steps_learned", "checkpoint.pt does not fit config.json (learner.env_steps_learned is 1000"),
    ("a NaN weight", "checkpoint.pt does not fit config.json (policy.logits_net.0.weight holds NaN or infinite"),
    ("a solve in a run that never solved", "checkpoint.pt: counters.solved_env_steps is 1: a run solves once"),
    ("a million recent returns", "checkpoint.pt: its recent_returns are not a list of at most 100"),
    ("a return above what the env gives", "(recent_returns hold 5, outside [-500, 0]"),
])
def test_a_resume_from_a_crafted_checkpoint_is_one_line_and_touches_nothing(ppo_copy, what, expected, capsys):
    change, _ = CRAFTED[what]
    path = ppo_copy / "checkpoint.pt"
    torch.save(tamper(torch.load(path, weights_only=True), change), path)
    before = {p.name: p.read_bytes() for p in ppo_copy.iterdir() if p.is_file()}
    assert main(["train", "--resume", str(ppo_copy), "--steps", "8192"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err and expected in err, err
    assert {p.name: p.read_bytes() for p in ppo_copy.iterdir() if p.is_file()} == before


def test_a_checkpoint_copied_out_of_its_run_still_loads(finished_runs, tmp_path):
    shutil.copy(finished_runs["ppo"] / "checkpoint.pt", tmp_path / "mine.pt")
    assert zenrl.load(Path(tmp_path / "mine.pt")).algo == "ppo"


@pytest.mark.parametrize("content", ["not an npz", "observations of another env"])
def test_a_resume_whose_visited_sample_cannot_continue_is_one_line_and_touches_nothing(ppo_copy, capsys, content):
    path = ppo_copy / "visited.npz"
    if content == "not an npz":
        path.write_bytes(b"PK\x03\x04 cut short")
    else:
        np.savez(path, observations=np.zeros((10, 4), np.float32), env_steps=np.zeros(10, np.int64), seen=np.int64(10))
    before = {p.name: p.read_bytes() for p in ppo_copy.iterdir() if p.is_file()}
    assert main(["train", "--resume", str(ppo_copy), "--steps", "8192"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err and f"{path}: not" in err, err
    assert {p.name: p.read_bytes() for p in ppo_copy.iterdir() if p.is_file()} == before


def test_the_returns_a_checkpoint_may_hold_come_from_the_envs_declared_rewards_and_time_limit(genuine, tmp_path):
    """Acrobot's -1 or 0 a step over at most 500 steps is [-500, 0]; an env that declares another range and
    limit gets its own bounds; one that declares none gets no bound but finiteness."""
    import gymnasium as gym

    from zenrl.actors.envs import env_info, return_bounds

    class Ranged(gym.Env):
        observation_space = gym.spaces.Box(-1.0, 1.0, (6,), np.float32)
        action_space = gym.spaces.Discrete(3)
        reward_range = (0.5, 2.0)

    gym.register("zenrl-test/Ranged-v0", entry_point=Ranged, max_episode_steps=10)
    try:
        assert return_bounds(env_info("Acrobot-v1")) == (-500.0, 0.0)
        assert return_bounds(env_info("zenrl-test/Ranged-v0")) == (0.5, 20.0)
        assert return_bounds(env_info("CartPole-v1")) is None  # Gymnasium declares no reward range for it
        crafted = tamper(genuine, lambda c: (c.update(recent_returns=[-300.0]), c["counters"].update(episodes=1),
                                             c["config"].update(env_id="zenrl-test/Ranged-v0")))
        torch.save(crafted, tmp_path / "checkpoint.pt")
        with pytest.raises(RunFileError, match=re.escape("recent_returns hold -300, outside [0.5, 20]")):
            zenrl.load(tmp_path / "checkpoint.pt")
    finally:
        gym.registry.pop("zenrl-test/Ranged-v0")


class Payload:
    def __reduce__(self):
        return (print, ("pickle executed",))


def test_a_checkpoint_holding_pickled_objects_is_refused(tmp_path, capsys):
    path = tmp_path / "model.pt"
    torch.save({"policy": {}, "sneaky": Payload()}, path)
    with pytest.raises(RunFileError, match="not a readable zenrl checkpoint .it holds pickled objects"):
        load_checkpoint(path)
    assert "pickle executed" not in capsys.readouterr().out
