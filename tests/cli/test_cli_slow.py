"""The command line as a new user meets it: help, refusals with reasons, extending and reusing runs."""
from __future__ import annotations

import itertools
import json
import subprocess
import sys

import pytest

from tests.helpers import TINY_FLAGS as TINY
from zenrl.cli.commands import main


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
