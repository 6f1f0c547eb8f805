"""The Python calls a notebook needs beside train and load: zenrl.evaluate, every plot drawing into the
caller's Axes and overlaying runs, zenrl.compare and zenrl.sweep, zenrl.render, figures that show in a
notebook without pyplot, and zenrl.explore redrawing in place."""
from __future__ import annotations

import io

import numpy as np
import pytest
from matplotlib.figure import Figure
from PIL import Image

import zenrl
from zenrl.cli.commands import main


@pytest.fixture(scope="module")
def dqn(finished_runs):
    return zenrl.Run(finished_runs["dqn"])


# --- zenrl.evaluate ------------------------------------------------------------------------

def test_evaluate_returns_mean_std_and_every_return_and_repeats_the_runs_own_evaluation(ppo):
    result = zenrl.evaluate(ppo.agent(), episodes=4)
    assert result.returns.shape == (4,)
    assert result.mean == pytest.approx(result.returns.mean()) and result.std == pytest.approx(result.returns.std())
    mean, std, returns = zenrl.evaluate(ppo.run_dir, episodes=4)  # a run directory, and unpacked
    np.testing.assert_array_equal(returns, result.returns)
    # the run's seed and its eval_episodes give the learner's final evaluation back
    final = zenrl.evaluate(ppo, episodes=ppo.config["eval_episodes"])
    assert final.mean == pytest.approx(ppo.summary["eval_mean"])


def test_evaluate_refuses_what_it_cannot_do(ppo):
    agent = ppo.agent()
    for bad in (0, -3, 2.5, True):
        with pytest.raises(zenrl.ConfigError, match="episodes must be a whole number > 0"):
            zenrl.evaluate(agent, episodes=bad)
    with pytest.raises(zenrl.ConfigError, match="other spaces"):
        zenrl.evaluate(agent, episodes=1, env_id="CartPole-v1")


def test_zenrl_eval_computes_its_returns_with_zenrl_evaluate(ppo, monkeypatch, capsys):
    import zenrl.api
    calls = []
    real = zenrl.api.evaluate

    def spy(*args, **kwargs):
        calls.append(args)
        return real(*args, **kwargs)
    monkeypatch.setattr(zenrl.api, "evaluate", spy)
    assert main(["eval", str(ppo.run_dir), "--episodes", "3", "--seed", "2"]) == 0
    assert len(calls) == 1 and calls[0][1:] == (3, "Acrobot-v1", 2)
    assert f"{spy(ppo.agent(), 3, None, 2).mean:.1f}" in capsys.readouterr().out


# --- plots: ax= and several runs ------------------------------------------------------------

def legend_texts(ax) -> list[str]:
    return [text.get_text() for text in ax.get_legend().get_texts()]


def episodes_run(run_dir, algo: str, seed: int, returns: list[float]) -> zenrl.Run:
    """A run directory with only what a learning curve reads: its config and its episodes."""
    import json

    import pandas as pd
    run_dir.mkdir(parents=True)
    (run_dir / "config.json").write_text(json.dumps({"algo": algo, "env_id": "Acrobot-v1", "seed": seed}))
    steps = np.cumsum([-r for r in returns])
    pd.DataFrame({"kind": "episode", "env_steps": steps, "wall_s": steps / 1000.0,
                  "episode_return": returns}).to_csv(run_dir / "metrics.csv", index=False)
    return zenrl.Run(run_dir)


def test_learning_curve_overlays_runs_and_groups_equal_labels(tmp_path):
    runs = [episodes_run(tmp_path / name, algo, seed, returns) for name, algo, seed, returns in (
        ("a", "ppo", 0, [-500.0, -300.0, -120.0]), ("b", "dqn", 0, [-500.0, -90.0]), ("c", "ppo", 1, [-400.0, -80.0]))]
    fig = zenrl.plots.learning_curve(runs, window=2, labels=["ppo", "dqn", "ppo"])
    left = fig.axes[0]
    assert [t for t in legend_texts(left) if not t.startswith("solved")] == ["ppo", "dqn"]
    means = [line for line in left.get_lines() if len(line.get_xdata()) and line.get_linestyle() == "-"]
    np.testing.assert_allclose(means[0].get_ydata(), [-400.0, -210.0])  # ppo seed 0's rolling mean of 2
    colours = [line.get_color() for line in means]
    assert colours[0] == colours[2] != colours[1]  # one colour per label
    assert zenrl.plots.learning_curve(runs[0]).axes[0].get_lines()[0].get_alpha() == 0.15  # one run: every episode
    with pytest.raises(ValueError, match="labels: 1 given for 2 run"):
        zenrl.plots.learning_curve(runs[:2], labels=["one"])


def test_learning_curve_draws_one_panel_into_the_callers_axes(ppo, dqn):
    fig = Figure()
    ax = fig.subplots()
    assert zenrl.plots.learning_curve([ppo, dqn], ax=ax, x="wall_s") is fig
    assert fig.axes == [ax] and ax.get_xlabel() == "wall time (s)"
    assert zenrl.plots.learning_curve(ppo, ax=ax).axes == [ax]  # a second curve on the same Axes
    assert len(zenrl.plots.learning_curve(ppo, x="env_steps").axes) == 1
    with pytest.raises(TypeError, match="draws one panel"):
        zenrl.plots.learning_curve(ppo, ax=Figure().subplots(1, 2))
    with pytest.raises(ValueError, match="x must be one of"):
        zenrl.plots.learning_curve(ppo, x="episodes")


def test_maps_draw_into_the_callers_axes_and_refuse_too_few(ppo):
    agent = ppo.agent()
    fig = Figure(figsize=(12, 6))
    axes = fig.subplots(2, 4)  # ppo has 6 panels: the last two are switched off
    assert zenrl.plots.maps(agent, v1=1.0, v2=-2.0, resolution=15, ax=axes) is fig
    drawn = [ax for ax in axes.flat if ax.images]
    assert len(drawn) == 6 and not any(ax.axison for ax in axes.flat[6:])
    expected = zenrl.plots.angle_maps(agent, 1.0, -2.0, resolution=15)["probs"][..., 0].T
    np.testing.assert_allclose(np.asarray(drawn[0].images[0].get_array()), expected, rtol=1e-6)
    with pytest.raises(ValueError, match="draws 6 panels; ax= gives 4 Axes"):
        zenrl.plots.maps(agent, ax=Figure().subplots(2, 2))
    with pytest.raises(ValueError, match="in one figure"):
        zenrl.plots.maps(agent, ax=[*Figure().subplots(1, 3), *Figure().subplots(1, 3)])


def test_the_other_multi_panel_figures_take_axes_too(ppo, dqn):
    agent = dqn.agent()
    fig = Figure()
    axes = fig.subplots(1, 4)
    assert zenrl.plots.velocity_grid(agent, v1s=(0.0,), v2s=(-2.0, 2.0), resolution=11, ax=axes) is fig
    expected = zenrl.plots.angle_maps(agent, 0.0, 2.0, resolution=11)["value"].T
    np.testing.assert_allclose(np.asarray(axes[2].images[0].get_array()), expected, rtol=1e-6)
    with pytest.raises(ValueError, match="draws 4 panels"):
        zenrl.plots.velocity_grid(agent, v1s=(0.0,), v2s=(-2.0, 2.0), ax=axes[:3])
    columns = zenrl.plots.training_columns(ppo.metrics, "ppo")
    fig = Figure()
    assert zenrl.plots.training_curves(ppo, ax=fig.subplots(1, len(columns))) is fig
    assert [ax.get_title() for ax in fig.axes] == columns
    fig = Figure()
    assert zenrl.plots.visited_states(ppo, v1=1.5, ax=fig.subplots(4, 4)) is fig
    with pytest.raises(ValueError, match="draws 16 panels"):
        zenrl.plots.visited_states(ppo, ax=Figure().subplots(3, 3))


def test_a_subfigures_axes_give_back_the_whole_figure(ppo):
    fig = Figure()
    left, _ = fig.subfigures(1, 2)
    assert zenrl.plots.learning_curve(ppo, ax=left.subplots()) is fig


def test_the_velocity_grid_fits_a_notebooks_width(dqn):
    width, _ = zenrl.plots.velocity_grid(dqn.agent(), resolution=11).get_size_inches() * 100
    assert width <= 1400


def test_a_returned_figure_shows_in_a_notebook_without_pyplot(ppo):
    from IPython.core.formatters import DisplayFormatter
    for fig in (zenrl.plots.learning_curve(ppo), zenrl.plots.maps(ppo.agent(), resolution=11)):
        data, _ = DisplayFormatter().format(fig)
        assert "image/png" in data
        picture = Image.open(io.BytesIO(data["image/png"]))
        assert picture.width >= 400 and np.asarray(picture.convert("L"), dtype=float).std() > 10


# --- zenrl.compare and zenrl.sweep -------------------------------------------------------------

def test_compare_and_sweep_refuse_bad_grids_before_anything_runs(tmp_path):
    out = tmp_path / "grid"
    cases = [(lambda: zenrl.sweep("ppo", {"nope": [1, 2]}, out=out), "--nope: no such setting"),
             (lambda: zenrl.sweep("ppo", {"clip_eps": [0.1, -1]}, out=out), "--clip-eps must be in"),
             (lambda: zenrl.sweep("ppo", {"clip_eps": 0.1}, out=out), "give a list of values"),
             (lambda: zenrl.sweep("ppo", {"clip_eps": [0.1, 0.1]}, out=out), "in the grid twice"),
             (lambda: zenrl.sweep("ppo", {"seed": [1, 2]}, out=out), "set by the sweep itself"),
             (lambda: zenrl.compare(["ppo", "nope"], out=out), "nope"),
             (lambda: zenrl.compare(["ppo"], seeds=0, out=out), "seeds must be a count of at least 1"),
             (lambda: zenrl.compare(["ppo"], seeds=[1, 1], out=out), "distinct"),
             (lambda: zenrl.compare(["ppo"], seed=3, out=out), "set by the grid"),
             (lambda: zenrl.compare(["ppo", "dqn"], ent_coef=0.1, out=out), "setting of"),
             (lambda: zenrl.compare(["ppo"], gamma=2.0, out=out), "--gamma"),
             (lambda: zenrl.sweep("dqn", {"replay_size": [1000, 10**11]}, out=out), "--replay-size .* of memory")]
    for call, message in cases:
        with pytest.raises(zenrl.ConfigError, match=message):
            call()
    assert not out.exists()


# --- zenrl.render -------------------------------------------------------------------------------

def test_render_writes_a_gif_and_returns_an_html_animation_for_a_notebook(ppo, tmp_path):
    agent = ppo.agent()
    result = zenrl.render(agent, tmp_path / "episode.gif", max_steps=20)
    assert result.path == tmp_path / "episode.gif" and result.frames == 21 and len(result.returns) == 1
    assert Image.open(result.path).n_frames == 21
    shown = zenrl.render(ppo, max_steps=10)
    assert shown.path is None and shown.frames == 11
    assert "<script" in shown._repr_html_() and "Animation" in shown._repr_html_()


def test_render_refuses_a_format_or_a_count_before_any_work(ppo, tmp_path, monkeypatch):
    monkeypatch.setattr("zenrl.animate.episode_frames", lambda *a: pytest.fail("played an episode first"))
    with pytest.raises(ValueError, match="give a .gif or an .mp4"):
        zenrl.render(ppo.agent(), tmp_path / "episode.avi")
    with pytest.raises(zenrl.ConfigError, match="episodes must be a whole number"):
        zenrl.render(ppo.agent(), episodes=0)
    assert not list(tmp_path.iterdir())


# --- zenrl.explore ---------------------------------------------------------------------------

def test_explore_redraws_in_place_without_drawing_the_figure_anew(ppo, monkeypatch):
    pytest.importorskip("ipywidgets")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    agent = ppo.agent()
    box = zenrl.explore(agent, resolution=21)
    figure, picture = box.figure, box.image.value
    assert "image/png" in box._repr_mimebundle_()  # what shows where no widget can
    # a slider's move renders only what changes: a full draw of the figure is what made it slow
    monkeypatch.setattr(FigureCanvasAgg, "draw", lambda self: pytest.fail("drew the whole figure again"))
    slider1, slider2 = box.children[0].children
    slider1.value, slider2.value = 2.0, -3.0
    assert box.figure is figure and box.image.value != picture
    drawn = [ax for ax in figure.axes if ax.get_title() == "V(s)"][0].images[0].get_array()
    np.testing.assert_allclose(np.asarray(drawn), zenrl.plots.angle_maps(agent, 2.0, -3.0, 21)["value"].T, rtol=1e-6)
    assert "dtheta1 = 2, dtheta2 = -3" in figure.get_suptitle()
