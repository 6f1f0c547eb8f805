"""The Python API a notebook uses: zenrl.train, zenrl.Run, zenrl.load, an Agent in a Gymnasium loop,
zenrl.plots, zenrl.explore."""
from __future__ import annotations

import sys

import gymnasium as gym
import numpy as np
import pytest

import zenrl
from zenrl.cli.commands import main


def test_a_loaded_agent_solves_acrobot_in_a_plain_gymnasium_loop(ppo_run):
    agent = zenrl.load(ppo_run.run_dir)
    env = gym.make("Acrobot-v1")
    returns = []
    for episode in range(20):
        obs, _ = env.reset(seed=10_000 + episode)
        total, done = 0.0, False
        while not done:
            action = agent.predict(obs)  # one observation, shape (6,), straight from the env
            assert isinstance(action, int)
            obs, reward, terminated, truncated, _ = env.step(action)
            total += reward
            done = terminated or truncated
        returns.append(total)
    # The first policy that solves evaluated at -83 to -97 in-process (docs/benchmarks.md); -100 is "solved".
    assert np.mean(returns) > -130, returns


def test_predict_and_describe_take_one_observation_or_a_batch(ppo_run):
    agent = zenrl.load(ppo_run.run_dir / "checkpoint.pt")
    batch = np.random.default_rng(0).uniform(-1, 1, size=(7, 6)).astype(np.float32)
    actions = agent.predict(batch)
    assert actions.shape == (7,) and actions.dtype == np.int64
    assert [agent.predict(row) for row in batch] == list(actions)
    described = agent.describe(batch)
    assert described["probs"].shape == (7, 3) and described["value"].shape == (7,)
    np.testing.assert_array_equal(described["greedy"], actions)
    one = agent.describe(batch[0])
    np.testing.assert_allclose(one["probs"], described["probs"][0], rtol=1e-6)
    assert one["greedy"] == actions[0]
    with pytest.raises(ValueError, match=r"shape \(6,\)"):
        agent.predict(np.zeros(4))


def test_probability_panels_share_one_colour_scale(ppo_run):
    fig = zenrl.plots.maps(ppo_run.agent())
    probability_images = [ax.images[0] for ax in fig.axes if ax.get_title().startswith("pi(")]
    assert len(probability_images) == 3
    assert {image.get_clim() for image in probability_images} == {(0.0, 1.0)}


def test_explore_redraws_the_maps_when_a_slider_moves(ppo_run):
    pytest.importorskip("ipywidgets")  # the test extra installs it; zenrl[notebook] is what users install
    agent = ppo_run.agent()
    box = zenrl.explore(agent, resolution=21)
    slider1, slider2 = box.children[0].children
    first = box.figure
    slider1.value, slider2.value = 2.0, -3.0
    assert box.figure is first  # redrawn in place
    drawn = [ax for ax in box.figure.axes if ax.get_title() == "pi(torque -1 | s)"][0].images[0].get_array()
    expected = zenrl.plots.angle_maps(agent, 2.0, -3.0, resolution=21)["probs"][..., 0].T
    np.testing.assert_allclose(np.asarray(drawn), expected, rtol=1e-6)


def test_explore_without_ipywidgets_names_the_extra(ppo_run, monkeypatch):
    monkeypatch.setitem(sys.modules, "ipywidgets", None)  # makes `import ipywidgets` fail
    with pytest.raises(ImportError, match=r"zenrl\[notebook\]"):
        zenrl.explore(ppo_run)


BAD_SETTINGS = [("gamma", 1.5, "1.5"), ("clip_eps", -1, "-1"), ("envs_per_actor", 0, "0"), ("hidden", "a,b", "a,b"),
                ("steps", "abc", "abc"), ("gamma", "high", "high"), ("lead_chunks", -2, "-2")]


@pytest.mark.parametrize("name, value, text", BAD_SETTINGS)
def test_settings_are_refused_exactly_as_the_command_line_refuses_them(name, value, text, capsys, tmp_path):
    flag = "--" + name.replace("_", "-")
    with pytest.raises(zenrl.ConfigError) as refused:
        zenrl.train(algo="ppo", run_dir=str(tmp_path / "api"), **{name: value})
    message = str(refused.value)
    assert message.startswith(flag)
    try:
        code = main(["train", "--algo", "ppo", "--run-dir", str(tmp_path / "cli"), flag, text])
    except SystemExit as exc:  # argparse refuses what it cannot convert
        code = exc.code
    assert code == 2
    err = capsys.readouterr().err
    assert message.removeprefix(flag).strip() in err and flag in err
    assert not (tmp_path / "api").exists() and not (tmp_path / "cli").exists()


def test_a_setting_of_another_algorithm_is_named_as_such(capsys, tmp_path):
    with pytest.raises(zenrl.ConfigError, match="--eps-start is a setting of dqn and qrdqn, not of ppo"):
        zenrl.train(algo="ppo", eps_start=0.5)
    assert main(["train", "--algo", "ppo", "--eps-start", "0.5", "--run-dir", str(tmp_path / "x")]) == 2
    assert "--eps-start is a setting of dqn and qrdqn, not of ppo" in capsys.readouterr().err
    with pytest.raises(zenrl.ConfigError, match="no such setting"):
        zenrl.train(algo="ppo", gama=0.9)
    with pytest.raises(zenrl.ConfigError, match="--algo 'nope'"):
        zenrl.train(algo="nope")


def test_settings_take_python_values_and_flag_text_alike():
    from zenrl.launch.options import config_from_settings
    a = config_from_settings("ppo", {"hidden": (128, 128), "steps": 1e5, "gamma": 1, "normalize_obs": False})
    b = config_from_settings("ppo", {"hidden": "128,128", "steps": "100000", "gamma": "1.0", "normalize_obs": False})
    assert a == b and a.hidden_sizes == (128, 128) and a.steps == 100_000 and isinstance(a.steps, int)


def test_the_api_takes_paths_and_numpy_scalars_and_refuses_what_cannot_be_meant(tmp_path):
    import pathlib

    from zenrl.launch.options import config_from_settings
    cfg = config_from_settings("ppo", {"run_dir": pathlib.Path(tmp_path / "r"), "steps": np.int64(20000),
                                       "gamma": np.float32(0.99), "ent-coef": 0.02})
    assert cfg.run_dir == str(tmp_path / "r") and cfg.steps == 20000 and cfg.ent_coef == 0.02
    assert cfg.gamma == pytest.approx(0.99)
    with pytest.raises(zenrl.ConfigError, match="overwrite must be True or False"):
        zenrl.train(algo="ppo", overwrite="no", run_dir=str(tmp_path / "x"))
    with pytest.raises(zenrl.ConfigError, match="--hidden"):
        zenrl.train(algo="ppo", hidden="64,,64")


def test_the_api_resumes_a_run_to_a_larger_budget(dqn_run):
    done = dqn_run.summary["env_steps"]
    with pytest.raises(zenrl.ConfigError, match="only steps may extend"):
        zenrl.train(algo="dqn", resume=dqn_run.run_dir, gamma=0.9)
    run = zenrl.train(algo="dqn", resume=dqn_run.run_dir, steps=done + 500)
    assert run.summary["env_steps"] >= done + 500 and run.config["steps"] == done + 500


def test_predict_refuses_observations_that_are_not_finite(ppo_run):
    agent = ppo_run.agent()
    with pytest.raises(ValueError, match="NaN or infinite"):
        agent.predict(np.full(6, np.nan))
    with pytest.raises(ValueError, match="finite"):
        zenrl.plots.maps(agent, v1=float("nan"))
