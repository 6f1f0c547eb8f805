"""The Python API a notebook uses: zenrl.train, zenrl.Run, zenrl.load, an Agent in a Gymnasium loop,
zenrl.plots, zenrl.explore."""
from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest
import torch
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

import zenrl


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
