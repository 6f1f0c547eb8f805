"""The figures and reports: each command writes its files, images are the expected size and not
blank, and map values are the networks' outputs at the grid points."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from zenrl.api import load
from zenrl.cli.commands import main
from zenrl.cli.figures import explore
from zenrl.plots import angle_maps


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


def test_sweep_refuses_unknown_settings_and_bad_values(tmp_path, capsys):
    assert main(["sweep", "--algo", "ppo", "--set", "nope=1,2", "--out", str(tmp_path / "a")]) == 2
    assert "--nope: no such setting" in capsys.readouterr().err
    assert main(["sweep", "--algo", "ppo", "--set", "clip-eps", "--out", str(tmp_path / "a")]) == 2
    assert "expected NAME=V1,V2" in capsys.readouterr().err
    assert main(["sweep", "--algo", "ppo", "--set", "clip-eps=0.1,-1", "--out", str(tmp_path / "b")]) == 2
    assert "--clip-eps must be in (0, 1)" in capsys.readouterr().err
    assert main(["compare", "--algos", "ppo,nope", "--out", str(tmp_path / "c")]) == 2


def test_explore_without_a_display_points_to_the_headless_grid(runs, monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    assert main(["explore", str(runs / "ppo")]) == 2
    assert "plot --velocity-grid" in capsys.readouterr().err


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
