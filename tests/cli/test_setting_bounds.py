"""Every setting is bounded before any file is written: integers by what torch, NumPy and msgpack hold
(the seed by what its derived actor seeds leave room for), and every size that allocates by what this
machine's memory holds. A refusal names the flag, the memory it would take and the limit."""
from __future__ import annotations

import dataclasses
import json
import typing

import pytest

import zenrl
from tests.helpers import TINY_FLAGS
from zenrl.actors.envs import env_info
from zenrl.algos import ALGORITHMS, ConfigError, get_algorithm, memory
from zenrl.algos.fields import MAX_SEED, flag_name
from zenrl.cli.commands import main
from zenrl.launch.rundir import prepare

ACROBOT = env_info("Acrobot-v1")
GIB = 1 << 30


def refused(capsys, tmp_path, *flags: str) -> str:
    """``zenrl train`` with ``flags``: exit code 2 with one line and no traceback, and no run directory."""
    run_dir = tmp_path / "run"
    assert main(["train", *flags, "--run-dir", str(run_dir)]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("\n") == 1, err
    assert not run_dir.exists(), "a file was written before the refusal"
    return err


@pytest.mark.parametrize("flags, expected", [
    (["--seed", "18446744073709551616"], f"--seed must be in [0, {MAX_SEED}], got 18446744073709551616"),
    (["--seed", str(2**32)], f"--seed must be in [0, {MAX_SEED}]"),
    (["--visited-sample", "100000000000"], "--visited-sample 100000000000 would take 8.7 TiB of memory"),
    (["--algo", "dqn", "--replay-size", "10000000000"], "--replay-size 10000000000 would take 819.6 GiB of memory"),
    (["--eval-episodes", "1000000000"], "--eval-episodes 1000000000 would take"),
    (["--algo", "ppo", "--batch-steps", "1000000000", "--minibatch-size", "64"], "--batch-steps 1000000000 would take"),
    (["--algo", "reinforce", "--episodes-per-update", "10000000"], "--episodes-per-update 10000000 would take"),
    (["--max-policy-lag", str(2**64)], f"--max-policy-lag {2**64} is beyond 1e+12"),
    (["--hidden", "4096,4096,4096"], "more than an actor accepts (at most 8 layers of at most 2048)"),
])
def test_a_setting_beyond_what_the_machine_holds_is_refused_before_any_file(capsys, tmp_path, flags, expected):
    err = refused(capsys, tmp_path, *TINY_FLAGS, *flags)
    assert expected in err, err
    if "memory" in expected:
        assert "a run may take at most" in err and "of this machine's" in err


def test_the_memory_limit_is_this_machines(capsys, tmp_path, monkeypatch):
    """A replay buffer a large machine holds is refused on a small one, naming the flag, the memory it
    would take and the limit; the same flags pass on the large one."""
    cfg = get_algorithm("dqn").config(replay_size=20_000_000).validate()
    monkeypatch.setattr(memory, "machine_memory", lambda: 64 * GIB)
    cfg.check_memory(ACROBOT)
    monkeypatch.setattr(memory, "machine_memory", lambda: 2 * GIB)
    err = refused(capsys, tmp_path, *TINY_FLAGS, "--algo", "dqn", "--replay-size", "20000000")
    assert "--replay-size 20000000 would take 1.6 GiB of memory; a run may take at most 1.0 GiB here, 50% of this " \
           "machine's 2.0 GiB" in err
    monkeypatch.setattr(memory, "machine_memory", lambda: None)  # a system that does not say: no refusal
    cfg.check_memory(ACROBOT)


def test_settings_that_fit_one_by_one_are_refused_together_naming_the_largest(monkeypatch):
    monkeypatch.setattr(memory, "machine_memory", lambda: 2 * GIB)
    cfg = get_algorithm("dqn").config(replay_size=6_000_000, visited_sample=6_000_000).validate()
    needs = dict(cfg.memory_needs(ACROBOT))
    assert needs["--replay-size 6000000"] < GIB and needs["--visited-sample 6000000"] < GIB
    with pytest.raises(ConfigError, match=r"^--visited-sample 6000000 would take \S+ MiB of memory and the run as a "
                                          r"whole 1\.\d GiB; a run may take at most 1\.0 GiB here"):
        cfg.check_memory(ACROBOT)


def test_the_actors_memory_counts_only_where_they_run(monkeypatch):
    """``zenrl learner``'s actors run on other machines: their environments are not this machine's."""
    monkeypatch.setattr(memory, "machine_memory", lambda: 8 * GIB)
    cfg = get_algorithm("dqn").config(actors=1024, envs_per_actor=512, chunk_steps=8).validate()
    cfg.check_memory(ACROBOT, actors_here=False)
    with pytest.raises(ConfigError, match="--envs-per-actor 512 with --chunk-steps 8 and --actors 1024 would take"):
        cfg.check_memory(ACROBOT, actors_here=True)


def test_the_python_api_refuses_as_the_command_line_does(tmp_path):
    with pytest.raises(ConfigError, match="--visited-sample 100000000000 would take"):
        zenrl.train(visited_sample=10**11, run_dir=tmp_path / "run", mode="inprocess")
    with pytest.raises(ConfigError, match="--seed must be in"):
        zenrl.train(seed=2**64, run_dir=tmp_path / "run", mode="inprocess")
    assert not (tmp_path / "run").exists()


def test_prepare_refuses_integers_nothing_could_hold_before_any_file(tmp_path):
    for settings in ({"seed": 2**64}, {"visited_sample": 2**64}, {"eval_every": 10**13}):
        cfg = get_algorithm("ppo").config(run_dir=str(tmp_path / "run"), **settings)
        with pytest.raises(ConfigError, match=flag_name(next(iter(settings)))):
            prepare(cfg)
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("algo", sorted(ALGORITHMS))
def test_every_integer_setting_of_every_algorithm_has_a_bound(algo):
    config_cls = ALGORITHMS[algo].config
    hints = typing.get_type_hints(config_cls)
    ints = [f.name for f in dataclasses.fields(config_cls) if hints[f.name] is int]
    assert "seed" in ints and "visited_sample" in ints
    for name in ints:
        with pytest.raises(ConfigError, match=flag_name(name)):
            config_cls(**{name: 2**64}).validate()


def test_a_resume_whose_config_cannot_fit_is_refused_and_touches_nothing(ppo_copy, capsys):
    config = ppo_copy / "config.json"
    values = json.loads(config.read_text())
    config.write_text(json.dumps({**values, "visited_sample": 10**11}))
    before = {p.name: p.read_bytes() for p in ppo_copy.iterdir() if p.is_file()}
    assert main(["train", "--resume", str(ppo_copy)]) == 2
    err = capsys.readouterr().err
    assert f"{config}: --visited-sample 100000000000 would take" in err and "Traceback" not in err
    assert {p.name: p.read_bytes() for p in ppo_copy.iterdir() if p.is_file()} == before


@pytest.mark.parametrize("flags", [["--algo", "dqn", "--n-step", "100000"], ["--algo", "ac", "--n-step", "5000"],
                                   ["--algo", "ppo", "--epochs", "5000"]])
def test_loop_counts_that_would_stall_every_update_are_bounded(capsys, tmp_path, flags):
    assert "at most 1000" in refused(capsys, tmp_path, *flags)
