"""Near-misses get a hint: the closest setting, Stable-Baselines3's names, one line for every refusal."""
from __future__ import annotations

import pytest

import zenrl
from zenrl.cli.commands import main
from zenrl.launch.options import config_from_settings


def cli_error(capsys, *argv: str) -> str:
    """The stderr of a refused command line: exit code 2, one line."""
    try:
        code = main(list(argv))
    except SystemExit as exc:  # argparse's own refusals exit
        code = exc.code
    captured = capsys.readouterr()
    assert code == 2 and captured.out == ""
    assert captured.err.count("\n") == 1, captured.err
    return captured.err


@pytest.mark.parametrize("name, value, hint", [("env", "Pendulum-v1", "did you mean --env-id?"),
                                               ("gama", 0.9, "did you mean --gamma?"),
                                               ("verbose", 0, "did you mean --quiet?"),
                                               ("total_timesteps", 10_000, "did you mean --steps?"),
                                               ("learning_rate", 1e-3, "did you mean --actor-lr or --critic-lr?")])
def test_a_near_miss_names_the_setting_it_was_meant_as(name, value, hint, capsys, tmp_path):
    with pytest.raises(zenrl.ConfigError, match=hint.replace("?", r"\?")):
        zenrl.train(algo="ppo", run_dir=str(tmp_path / "api"), **{name: value})
    err = cli_error(capsys, "train", f"--{name.replace('_', '-')}", str(value), "--run-dir", str(tmp_path / "cli"))
    # the command line takes a flag's unambiguous prefix, so --env is refused as the prefix of two flags
    assert (hint if name != "env" else "--env could match --env-id, --env-kwargs, --envs-per-actor") in err
    assert not (tmp_path / "api").exists() and not (tmp_path / "cli").exists()


def test_the_hint_follows_the_algorithm(capsys):
    with pytest.raises(zenrl.ConfigError, match=r"did you mean --lr\?"):
        zenrl.train(algo="dqn", learning_rate=1e-3)
    with pytest.raises(zenrl.ConfigError, match=r"did you mean --epochs\?"):
        zenrl.train(algo="ppo", epoch=4)


def test_a_grid_gets_the_same_hints(tmp_path):
    with pytest.raises(zenrl.ConfigError, match=r"--gama: no such setting; did you mean --gamma\?"):
        zenrl.sweep("ppo", {"gama": [0.9, 0.99]}, seeds=1, out=tmp_path / "sweep")
    with pytest.raises(zenrl.ConfigError, match=r"did you mean --env-id\?"):
        zenrl.compare(["ppo"], seeds=1, out=tmp_path / "compare", env="CartPole-v1")
    assert not (tmp_path / "sweep").exists() and not (tmp_path / "compare").exists()


def test_a_wrong_choice_is_one_line_with_the_closest_choice(capsys):
    err = cli_error(capsys, "train", "--algo", "ppo2")
    assert "invalid choice: 'ppo2'" in err and "did you mean ppo?" in err and "usage:" not in err
    err = cli_error(capsys, "train", "--mode", "inproc")
    assert "did you mean inprocess?" in err
    assert "usage:" not in cli_error(capsys, "actor")  # a missing required flag: one line too
    assert "usage:" not in cli_error(capsys, "train", "--steps", "many")


def test_an_int_is_one_hidden_layer_in_the_api_and_a_grid():
    assert config_from_settings("ppo", {"hidden": 64}).hidden_sizes == (64,)
    assert config_from_settings("ppo", {"hidden": (128, 64)}).hidden_sizes == (128, 64)
    from zenrl.launch.grid_settings import grid_settings
    assert [s.overrides["hidden"] for s in grid_settings("ppo", {"hidden": [64, (32, 32)]})] == ["64", "32,32"]
    with pytest.raises(zenrl.ConfigError, match="--hidden"):
        config_from_settings("ppo", {"hidden": True})
