"""The command line as a new user meets it: help, refusals with reasons, extending and reusing runs."""
from __future__ import annotations

import itertools
import json
import subprocess
import sys

import pytest

from tests.helpers import TINY_FLAGS as TINY
from zenrl.cli.commands import main
from zenrl.launch.options import config_from_dict


def help_of(*command: str) -> str:
    """What ``zenrl COMMAND --help`` prints as a user runs it, 200 columns wide."""
    result = subprocess.run([sys.executable, "-m", "zenrl", *command, "--help"], capture_output=True, text=True,
                            timeout=60, env={"COLUMNS": "200", "PATH": ""})
    assert result.returncode == 0, result.stderr
    return result.stdout


@pytest.fixture
def help_here(capsys, monkeypatch):
    """``help_here(*command)``: the same help, printed by the command line's parser in this process, so that
    a test of many commands' help pays no interpreter start for each."""
    monkeypatch.setenv("COLUMNS", "200")

    def help_text(*command: str) -> str:
        with pytest.raises(SystemExit) as exited:
            main([*command, "--help"])
        assert exited.value.code == 0
        return capsys.readouterr().out
    return help_text


@pytest.mark.slow
def test_help_shows_each_default_once_and_never_an_empty_one():
    text = help_of("train")
    for line in text.splitlines():
        assert line.count("(default") <= 1, line
    assert "(default: )" not in text and "(default: False)" not in text
    assert "(default runs/<algo>-seed<seed>-<time>-<id>)" in text


@pytest.mark.slow
@pytest.mark.parametrize("command, flag", [("learner", "--listen"), ("actor", "--give-up-after"),
                                           ("eval", "--episodes"), ("plot", "--window"), ("render", "--episodes"),
                                           ("compare", "--seeds"), ("sweep", "--seeds"), ("watch", "--connect")])
def test_every_command_shows_its_defaults(command, flag, help_here):
    text = help_here(command)
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.strip().startswith(flag))
    # the flag's entry: its line and the help wrapped under it, up to the next flag
    entry = " ".join([lines[start], *itertools.takewhile(lambda line: not line.strip().startswith("-"),
                                                        lines[start + 1:])])
    assert "(default" in entry or (flag == "--connect" and "default:" in text), entry


@pytest.mark.slow
def test_render_flags_have_help_and_grids_say_how_their_defaults_differ(help_here):
    render = help_here("render")
    assert "greedy episodes, one after the other" in render and ".mp4" in render
    for command in ("compare", "sweep"):
        text = " ".join(help_here(command).split())
        assert "default to --mode inprocess and --stop-when-solved" in text


def test_normalise_returns_is_now_normalize_returns_and_the_old_spelling_still_works(tmp_path):
    assert main(["train", "--algo", "reinforce", *TINY, "--no-normalise-returns",
                 "--run-dir", str(tmp_path / "a")]) == 0
    assert json.loads((tmp_path / "a" / "config.json").read_text())["normalize_returns"] is False
    old = config_from_dict({"algo": "reinforce", "normalise_returns": False})  # a config.json from before
    assert old.normalize_returns is False


@pytest.mark.parametrize("flags, reason", [
    (["--algo", "dqn", "--learning-starts", "10000000"], "no gradient step would ever run"),
    (["--algo", "dqn", "--eps-start", "0.01", "--eps-end", "0.5"], "epsilon would rise"),
    (["--algo", "ppo", "--clip-eps", "5"], "--clip-eps must be in (0, 1)"),
])
def test_settings_that_cannot_work_are_refused_with_the_reason(flags, reason, tmp_path, capsys):
    assert main(["train", *flags, "--run-dir", str(tmp_path / "r")]) == 2
    assert reason in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_plot_refuses_an_empty_window(finished_runs, capsys):
    assert main(["plot", str(finished_runs["ppo"]), "--window", "0"]) == 2
    assert "--window must be at least 1 episode" in capsys.readouterr().err


def test_a_finished_run_is_extended_with_steps_and_not_evaluated_again_without(ppo_copy, capsys):
    finished = ppo_copy
    summary = json.loads((finished / "summary.json").read_text())
    before = (finished / "summary.json").read_bytes()
    assert main(["train", "--resume", str(finished)]) == 2
    assert "already finished" in capsys.readouterr().err
    assert main(["train", "--resume", str(finished), "--steps", str(summary["env_steps"])]) == 2
    assert "give more" in capsys.readouterr().err
    assert (finished / "summary.json").read_bytes() == before
    assert main(["train", "--resume", str(finished), "--steps", "12000"]) == 0
    extended = json.loads((finished / "summary.json").read_text())
    assert 12000 <= extended["env_steps"] < 12000 + 4096 and extended["updates"] > summary["updates"]
    assert json.loads((finished / "config.json").read_text())["steps"] == 12000
    assert main(["train", "--resume", str(finished), "--steps", "13000", "--gamma", "0.9"]) == 2
    assert "only --steps may extend" in capsys.readouterr().err


def test_config_file_gives_settings_and_flags_override_it(tmp_path, finished_runs):
    finished = finished_runs["ppo"]
    settings = tmp_path / "settings.json"
    settings.write_text(json.dumps({"algo": "ppo", "gamma": 0.95, "hidden": [32, 32], "ent_coef": 0.02}))
    assert main(["train", "--config", str(settings), "--gamma", "0.9", *TINY, "--run-dir", str(tmp_path / "a")]) == 0
    config = json.loads((tmp_path / "a" / "config.json").read_text())
    assert (config["gamma"], config["hidden"], config["ent_coef"]) == (0.9, "32,32", 0.02)
    # A run's own config.json starts a new run with its settings, in a new directory
    assert main(["train", "--config", str(finished / "config.json"), "--seed", "3", "--run-dir",
                 str(tmp_path / "b")]) == 0
    again = json.loads((tmp_path / "b" / "config.json").read_text())
    original = json.loads((finished / "config.json").read_text())
    assert again["seed"] == 3 and again["steps"] == original["steps"] and again["run_id"] != original["run_id"]


def test_a_bad_config_file_is_named(tmp_path, capsys):
    settings = tmp_path / "settings.json"
    settings.write_text(json.dumps({"algo": "ppo", "eps_start": 0.5}))
    assert main(["train", "--config", str(settings)]) == 2
    assert "--config: --eps-start is a setting of dqn and qrdqn, not of ppo" in capsys.readouterr().err
    settings.write_text("{ not json")
    assert main(["train", "--config", str(settings)]) == 2
    assert f"{settings}: bad JSON at line 1" in capsys.readouterr().err


@pytest.mark.slow
def test_progress_shows_the_budget_share_an_eta_and_where_the_run_goes(tmp_path, capsys):
    run_dir = tmp_path / "run"
    assert main(["train", "--algo", "ppo", "--mode", "inprocess", "--steps", "40000", "--progress-every", "0.3",
                 "--eval-episodes", "2", "--run-dir", str(run_dir)]) == 0
    out = capsys.readouterr().out
    assert f"run dir {run_dir}" in out.splitlines()[0]
    lines = [line for line in out.splitlines() if line.startswith("[ppo]") and "steps/s" in line]
    assert lines, out
    first = lines[0]
    assert "/ 40,000 steps" in first and "%" in first and "ETA" in first and "|  |" not in first
    rate = float(first.split(" steps/s")[0].split("|")[-1].replace(",", ""))
    assert rate > 1000, first  # not the steps since the clock's epoch
    assert "evaluating the greedy policy over 2 episodes" in out
    assert json.loads((run_dir / "summary.json").read_text())["run_dir"] == str(run_dir)


@pytest.mark.slow
def test_eval_every_logs_greedy_evaluations_that_the_learning_curve_draws(tmp_path):
    import pandas as pd

    import zenrl
    run_dir = tmp_path / "run"
    assert main(["train", "--algo", "ppo", *TINY, "--steps", "20000", "--eval-every", "8192",
                 "--eval-every-episodes", "3", "--run-dir", str(run_dir)]) == 0
    metrics = pd.read_csv(run_dir / "metrics.csv")
    evaluations = metrics[metrics["kind"] == "eval"]
    assert len(evaluations) == 2 and (evaluations["env_steps"] >= [8192, 16384]).all()
    assert evaluations["eval_mean"].between(-500, 0).all() and evaluations["eval_std"].notna().all()
    fig = zenrl.plots.learning_curve(zenrl.Run(run_dir))
    labels = [text.get_text() for text in fig.axes[0].get_legend().get_texts()]
    assert "greedy evaluation (mean, std)" in labels


def test_a_grid_says_how_far_it_is_between_finished_runs(capsys):
    import time
    from concurrent.futures import ThreadPoolExecutor

    from zenrl.launch.grid import finished_with_progress
    with ThreadPoolExecutor(2) as pool:
        futures = [pool.submit(time.sleep, 0.05), pool.submit(time.sleep, 0.6)]
        assert len(list(finished_with_progress(futures, 2, every_s=0.2))) == 2
    lines = [line for line in capsys.readouterr().out.splitlines() if "runs done" in line]
    assert lines and lines[0].startswith("zenrl: 1/2 runs done, 1 to go") and "s to go" in lines[0]


def test_watching_a_finished_run_says_it_has_finished(finished_runs, capsys):
    assert main(["watch", str(finished_runs["ppo"]), "--duration", "1"]) == 2
    assert "the run has finished" in capsys.readouterr().err


@pytest.mark.parametrize("command, message", [
    (["compare", "--algos", ""], "--algos names no algorithm"),
    (["compare", "--algos", "ppo,ppo"], "names an algorithm twice"),
    (["sweep", "--algo", "ppo", "--set", "clip-eps=0.1", "--set", "clip-eps=0.2"], "--set clip_eps given twice"),
    (["sweep", "--algo", "ppo", "--set", "eps-start=0.5"], "--eps-start is a setting of dqn and qrdqn, not of ppo"),
])
def test_grids_that_cannot_mean_what_they_say_are_refused(command, message, tmp_path, capsys):
    assert main([*command, "--seeds", "1", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()
