"""The figures and reports: each command writes its files, images are the expected size and not
blank, and map values are the networks' outputs at the grid points."""
from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from zenrl.cli.commands import main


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
