"""The figures and reports: each command writes its files, images are the expected size and not
blank, and map values are the networks' outputs at the grid points."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from PIL import Image

from zenrl.api import load
from zenrl.cli.commands import main
from zenrl.cli.figures import explore
from zenrl.plots import angle_maps


@pytest.fixture(scope="module")
def runs(finished_runs):
    """The folder of the session's short PPO run and short DQN run, ``runs / "ppo"`` and ``runs / "dqn"``
    (they need not have learned: the figures draw what is there). Read them only."""
    assert finished_runs["dqn"].parent == finished_runs["ppo"].parent
    return finished_runs["ppo"].parent


def assert_image(path, min_width=400, min_height=300):
    image = Image.open(path)
    assert image.width >= min_width and image.height >= min_height, (path, image.size)
    pixels = np.asarray(image.convert("L"), dtype=float)
    assert pixels.std() > 10, f"{path} looks blank"


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["ppo", "dqn"])
def test_plot_writes_every_figure(runs, algo, tmp_path, capsys):
    out = tmp_path / "figs"
    assert main(["plot", str(runs / algo), "--out", str(out), "--velocity-grid", "--v1", "1.5"]) == 0
    names = {"learning_curve.png", "training_curves.png", "maps.png", "visited_states.png", "maps_velocity_grid.png"}
    assert names <= {p.name for p in out.iterdir()}
    for name in names:
        assert_image(out / name)
    assert_image(out / "maps.png", min_width=1200)  # one panel per action and more


def test_ppo_maps_are_the_networks_outputs_at_grid_points(runs):
    agent = load(runs / "ppo")
    maps = angle_maps(agent, v1=1.0, v2=-2.0, resolution=21)
    assert set(maps) >= {"probs", "greedy", "value"} and maps["probs"].shape == (21, 21, 3)
    rng = np.random.default_rng(0)
    for i, j in rng.integers(0, 21, size=(10, 2)):
        t1, t2 = maps["theta1"][i, j], maps["theta2"][i, j]
        obs = torch.tensor([[np.cos(t1), np.sin(t1), np.cos(t2), np.sin(t2), 1.0, -2.0]], dtype=torch.float32)
        with torch.no_grad():
            probs = torch.softmax(agent.policy.logits_net(agent.policy.normalizer(obs)), dim=1)[0].numpy()
            value = agent.critic(obs)[0].item()
        np.testing.assert_allclose(maps["probs"][i, j], probs, rtol=1e-5, atol=1e-6)
        assert maps["greedy"][i, j] == probs.argmax()
        assert maps["value"][i, j] == pytest.approx(value, rel=1e-5, abs=1e-5)


def test_dqn_maps_are_q_values_and_their_max(runs):
    agent = load(runs / "dqn")
    maps = angle_maps(agent, resolution=15)
    assert maps["q"].shape == (15, 15, 3)
    np.testing.assert_allclose(maps["value"], maps["q"].max(axis=-1))
    t1, t2 = maps["theta1"][3, 11], maps["theta2"][3, 11]
    obs = torch.tensor([[np.cos(t1), np.sin(t1), np.cos(t2), np.sin(t2), 0.0, 0.0]], dtype=torch.float32)
    with torch.no_grad():
        np.testing.assert_allclose(maps["q"][3, 11], agent.policy(obs)[0].numpy(), rtol=1e-5, atol=1e-5)


def test_explore_sliders_redraw_the_maps_headless(runs):
    agent = load(runs / "ppo")
    fig, (slider1, slider2), _ = explore(agent, show=False, resolution=21)
    slider1.set_val(2.0)  # fires the redraw
    slider2.set_val(-3.0)
    drawn = fig.axes[0].images[0].get_array()
    expected = angle_maps(agent, 2.0, -3.0, resolution=21)["probs"][..., 0].T
    np.testing.assert_allclose(np.asarray(drawn), expected, rtol=1e-6)


@pytest.mark.slow
def test_render_writes_an_animated_gif(runs, tmp_path, capsys):
    out = tmp_path / "episode.gif"
    assert main(["render", str(runs / "ppo"), "--out", str(out), "--episodes", "1", "--max-steps", "30"]) == 0
    gif = Image.open(out)
    assert 10 <= gif.n_frames <= 31 and gif.size[0] >= 300  # an episode cut at --max-steps
    gif.seek(gif.n_frames // 2)
    assert np.asarray(gif.convert("L"), dtype=float).std() > 5
    assert "frames of 1 greedy episode" in capsys.readouterr().out


@pytest.mark.slow
def test_sweep_writes_its_report_and_does_not_repeat_finished_runs(tmp_path, capsys):
    out = tmp_path / "sweep"
    args = ["sweep", "--algo", "ppo", "--set", "clip-eps=0.1,0.3", "--seeds", "2", "--steps", "4096",
            "--no-stop-when-solved", "--out", str(out)]
    assert main(args) == 0
    for name in ("table.md", "table.csv", "runs.csv"):
        assert (out / name).stat().st_size > 0
    for name in ("curves_env_steps.png", "curves_wall_time.png"):
        assert_image(out / name)
    table = (out / "table.md").read_text()
    assert "ppo clip_eps=0.1" in table and "ppo clip_eps=0.3" in table
    summaries = sorted(out.glob("runs/*/summary.json"))
    assert len(summaries) == 4
    assert json.loads(summaries[0].read_text())["env_steps"] >= 4096
    before = {p: p.stat().st_mtime_ns for p in summaries}
    capsys.readouterr()
    assert main(args) == 0
    assert "4 finished already, 0 to run" in capsys.readouterr().out
    assert {p: p.stat().st_mtime_ns for p in summaries} == before


def test_sweep_refuses_unknown_settings_and_bad_values(tmp_path, capsys):
    assert main(["sweep", "--algo", "ppo", "--set", "nope=1,2", "--out", str(tmp_path / "a")]) == 2
    assert "--nope: no such setting" in capsys.readouterr().err
    assert main(["sweep", "--algo", "ppo", "--set", "clip-eps", "--out", str(tmp_path / "a")]) == 2
    assert "expected NAME=V1,V2" in capsys.readouterr().err
    assert main(["sweep", "--algo", "ppo", "--set", "clip-eps=0.1,-1", "--out", str(tmp_path / "b")]) == 2
    assert "--clip-eps must be in (0, 1)" in capsys.readouterr().err
    assert main(["compare", "--algos", "ppo,nope", "--out", str(tmp_path / "c")]) == 2


@pytest.mark.slow
def test_a_killed_sweep_leaves_no_worker_training_on(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    from tests.helpers import survivors

    sweep = subprocess.Popen([sys.executable, "-m", "zenrl", "sweep", "--algo", "ppo", "--set", "clip-eps=0.1,0.2",
                              "--seeds", "2", "--steps", "50000000", "--out", str(tmp_path)],
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 60
        while not list(tmp_path.glob("runs/*/metrics.csv")) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert list(tmp_path.glob("runs/*/metrics.csv")), "no run started"
        children = subprocess.run(["ps", "-o", "pid=", "--ppid", str(sweep.pid)], capture_output=True,
                                  text=True).stdout.split()
        workers = [int(pid) for pid in children]
        os.kill(sweep.pid, signal.SIGKILL)
        sweep.wait(timeout=10)
        left = survivors(workers, timeout_s=30)
    finally:
        sweep.kill()
    assert workers and not left, "a worker outlived its sweep"
    stopped = [json.loads(p.read_text()) for p in tmp_path.glob("runs/*/summary.json")]
    assert stopped and all(s["stopped_by"] == "SIGINT" for s in stopped)  # each stopped cleanly, summarised
    assert len(list(tmp_path.glob("runs/*/metrics.csv"))) <= 2  # and no worker started another run


@pytest.mark.slow
def test_compare_writes_the_report_for_every_algorithm(tmp_path):
    out = tmp_path / "compare"
    assert main(["compare", "--algos", "ppo,reinforce", "--seeds", "1", "--steps", "4096", "--no-stop-when-solved",
                 "--out", str(out)]) == 0
    table = (out / "table.csv").read_text()
    assert "ppo" in table and "reinforce" in table
    assert len(list(out.glob("runs/*/summary.json"))) == 2
    assert_image(out / "curves_env_steps.png")


def test_explore_without_a_display_points_to_the_headless_grid(runs, monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    assert main(["explore", str(runs / "ppo")]) == 2
    assert "plot --velocity-grid" in capsys.readouterr().err


@pytest.fixture(scope="module")
def cartpole(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("cartpole") / "run"
    assert main(["train", "--algo", "ppo", "--env-id", "CartPole-v1", "--mode", "inprocess", "--steps", "4096",
                 "--eval-episodes", "1", "--progress-every", "0", "--run-dir", str(run_dir)]) == 0
    return run_dir


@pytest.mark.slow
def test_plot_of_another_env_draws_its_curves_and_states_and_says_why_there_are_no_maps(cartpole, capsys):
    assert main(["plot", str(cartpole)]) == 0
    captured = capsys.readouterr()
    assert "no maps: they are drawn over two joint angles, and the record of CartPole-v1 has none" in captured.err
    names = {p.name for p in (cartpole / "figures").glob("*.png")}
    assert names == {"learning_curve.png", "training_curves.png", "visited_states.png"}
    for name in names:
        assert_image(cartpole / "figures" / name)
    import zenrl
    fig = zenrl.plots.visited_states(zenrl.Run(cartpole))
    assert len(fig.axes) == 16  # a pair plot over CartPole's four observation dimensions


@pytest.mark.slow
def test_render_of_another_env_uses_its_own_drawing(cartpole, tmp_path, capsys):
    out = tmp_path / "cartpole.gif"
    assert main(["render", str(cartpole), "--out", str(out), "--max-steps", "30"]) == 0
    gif = Image.open(out)
    assert 10 <= gif.n_frames <= 31 and gif.size[0] >= 300
    gif.seek(gif.n_frames // 2)
    assert np.asarray(gif.convert("L"), dtype=float).std() > 5


def test_an_mp4_without_ffmpeg_is_refused_before_any_work(runs, tmp_path, capsys, monkeypatch):
    from matplotlib import animation
    monkeypatch.setattr(animation.writers, "is_available", lambda name: False)
    monkeypatch.setattr("zenrl.api.load", lambda path: pytest.fail("loaded the policy before refusing"))
    assert main(["render", str(runs / "ppo"), "--out", str(tmp_path / "e.mp4")]) == 2
    assert "an MP4 needs ffmpeg" in capsys.readouterr().err
    assert main(["render", str(runs / "ppo"), "--out", str(tmp_path / "e.avi")]) == 2
    assert not list(tmp_path.iterdir())


def test_render_of_a_missing_path_is_one_line(tmp_path, capsys):
    assert main(["render", str(tmp_path / "nowhere")]) == 2
    err = capsys.readouterr().err
    assert "no checkpoint there" in err and "Traceback" not in err


@pytest.mark.parametrize("algo, panels", [("ppo", 6), ("dqn", 8)])
def test_maps_fill_their_grid_and_dqn_shows_each_actions_advantage(runs, algo, panels):
    import zenrl
    agent = zenrl.load(runs / algo)
    fig = zenrl.plots.maps(agent, resolution=15)
    drawn = [ax for ax in fig.axes if ax.images]
    assert len(drawn) == panels and all(ax.axison for ax in drawn)
    assert not [ax for ax in fig.axes if not ax.axison]  # no empty slot left in the grid
    if algo == "dqn":
        maps = zenrl.plots.angle_maps(agent, resolution=15)
        advantage = [ax for ax in drawn if "- max_b Q" in ax.get_title()]
        assert len(advantage) == 3
        expected = maps["q"][..., 0] - maps["q"].max(axis=-1)
        np.testing.assert_allclose(np.asarray(advantage[0].images[0].get_array()), expected.T, rtol=1e-6)
        assert len({ax.images[0].get_clim() for ax in advantage}) == 1  # one scale for the three


def test_the_explorer_window_fits_a_1400_by_1000_screen(runs):
    agent = load(runs / "dqn")
    fig, _, _ = explore(agent, show=False, resolution=11)
    width, height = fig.get_size_inches() * 100
    assert width <= 1400 and height <= 1000


def test_each_animation_frame_says_the_action_and_the_return_so_far(runs):
    from zenrl.animate import caption, episode_frames
    frames, returns = episode_frames(load(runs / "ppo"), episodes=1, seed=0, max_steps=20)
    assert [f.step for f in frames] == list(range(21))
    assert all(f.action in (0, 1, 2) for f in frames[:-1]) and frames[-1].action is None
    text = caption(frames[5], 1, ("torque -1", "torque 0", "torque +1"))
    assert "step 5" in text and "return -5" in text and "action: torque" in text
