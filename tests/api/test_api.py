"""The Python API a notebook uses: zenrl.train, zenrl.Run, zenrl.load, an Agent in a Gymnasium loop,
zenrl.plots, zenrl.explore."""
from __future__ import annotations

import subprocess
import sys
import textwrap

import gymnasium as gym
import numpy as np
import pytest
import torch
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

import zenrl
from zenrl.cli.commands import main


@pytest.fixture(scope="module")
def ppo_run(tmp_path_factory):
    """PPO trained in-process until it solves (seed 0 solves near 190k steps; the budget leaves 2x)."""
    run_dir = tmp_path_factory.mktemp("api") / "ppo"
    return zenrl.train(algo="ppo", mode="inprocess", seed=0, steps=400_000, stop_when_solved=True,
                       eval_episodes=10, progress_every=0, run_dir=str(run_dir))


@pytest.fixture(scope="module")
def dqn_run(tmp_path_factory):
    """A short DQN run whose epsilon has decayed to its end (it need not have learned)."""
    run_dir = tmp_path_factory.mktemp("api") / "dqn"
    return zenrl.train(algo="dqn", mode="inprocess", steps=3000, eps_decay_steps=1000, learning_starts=500,
                       hidden=(32, 32), eval_episodes=0, progress_every=0, run_dir=str(run_dir))


@pytest.mark.slow
def test_train_returns_a_run_that_opens_its_files(ppo_run):
    assert isinstance(ppo_run, zenrl.Run)
    again = zenrl.Run(ppo_run.run_dir)
    assert again.config["algo"] == "ppo" and again.config["steps"] == 400_000
    assert again.summary["solved"] is True and again.summary["env_steps"] < 400_000
    metrics = again.metrics
    assert {"episode", "update"} <= set(metrics["kind"])
    assert metrics["env_steps"].max() <= again.summary["env_steps"]
    with pytest.raises(FileNotFoundError, match="config.json"):
        zenrl.Run(ppo_run.run_dir / "nowhere")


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


@pytest.mark.slow
def test_sampling_a_dqn_agent_uses_the_runs_final_epsilon_not_the_first(dqn_run):
    agent = zenrl.load(dqn_run.run_dir)
    obs = np.tile(np.array([1.0, 0.0, 1.0, 0.0, 0.5, -0.5], dtype=np.float32), (6000, 1))
    greedy = agent.predict(obs[0])
    sampled = agent.predict(obs, deterministic=False)
    eps = agent.cfg.epsilon(agent.env_steps)
    assert eps == pytest.approx(0.02)
    # epsilon-greedy picks another action with probability eps * (A - 1) / A = 0.0133; at eps 1 it is 0.67
    assert 0.003 < np.mean(sampled != greedy) < 0.03
    assert set(agent.describe(obs[:2])) == {"q", "value", "greedy"}
    with pytest.raises(TypeError, match="env_steps"):
        agent.policy.act(torch.as_tensor(obs[:2]))  # an exploring act() must say where epsilon stands


def _pixels(fig: Figure) -> np.ndarray:
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].mean(axis=-1)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["learning_curve", "training_curves", "maps", "velocity_grid", "visited_states"])
def test_every_plot_returns_a_figure_that_is_not_blank(ppo_run, name):
    function = getattr(zenrl.plots, name)
    source = ppo_run.agent() if name in ("maps", "velocity_grid") else ppo_run
    fig = function(source)
    assert isinstance(fig, Figure)
    pixels = _pixels(fig)
    assert pixels.shape[0] >= 300 and pixels.shape[1] >= 400
    assert pixels.std() > 10, f"{name} looks blank"
    if name in ("maps", "velocity_grid"):  # maps take a Run as well as an Agent
        assert isinstance(function(ppo_run), Figure)


def test_probability_panels_share_one_colour_scale(ppo_run):
    fig = zenrl.plots.maps(ppo_run.agent())
    probability_images = [ax.images[0] for ax in fig.axes if ax.get_title().startswith("pi(")]
    assert len(probability_images) == 3
    assert {image.get_clim() for image in probability_images} == {(0.0, 1.0)}


@pytest.mark.slow
def test_importing_zenrl_selects_no_matplotlib_backend(ppo_run):
    script = textwrap.dedent(f"""
        import matplotlib
        import zenrl, zenrl.plots
        fig = zenrl.plots.learning_curve(zenrl.Run({str(ppo_run.run_dir)!r}))
        assert matplotlib.rcParams._get_backend_or_none() is None, matplotlib.rcParams._get_backend_or_none()
        matplotlib.use("pdf")
        zenrl.plots.maps(zenrl.load({str(ppo_run.run_dir)!r}))
        print(matplotlib.get_backend())
    """)
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "pdf"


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


@pytest.mark.slow
def test_processes_mode_from_a_script_without_a_main_guard_shows_progress_in_its_own_stdout(tmp_path):
    # A notebook's __main__ has no file, and a script's has no `if __name__ == "__main__"` guard:
    # children must never import it, and their output must reach the caller's sys.stdout (a notebook
    # cell replaces sys.stdout, not file descriptor 1).
    script = tmp_path / "notebook_like.py"
    script.write_text(textwrap.dedent(f"""
        import contextlib, io
        import zenrl
        captured = io.StringIO()
        with contextlib.redirect_stdout(captured):
            run = zenrl.train(algo="ppo", mode="processes", steps=40_000, eval_episodes=2, progress_every=0.2,
                              run_dir={str(tmp_path / "run")!r})
        text = captured.getvalue()
        assert "steps/s" in text and "greedy eval" in text, text
        assert run.summary["env_steps"] >= 40_000
        print("OK", run.summary["actors_seen"])
    """))
    result = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=180)
    assert result.returncode == 0, result.stdout + result.stderr
    assert result.stdout.split()[0] == "OK"
    assert "steps/s" not in result.stdout  # it went to the redirected stream, not around it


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
