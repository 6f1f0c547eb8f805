"""Progress where it is read: one line rewritten in place on a terminal, a line each time into a pipe,
and in a notebook one updating progress bar, fed by the run's metrics, in place of the progress lines
and the result block, in both modes."""
from __future__ import annotations

import io
import os
import sys
from types import SimpleNamespace

import pytest

import zenrl.notebook
from tests.helpers import metrics_every
from zenrl.algos import get_algorithm
from zenrl.learner.progress import BAR_ENV, ProgressLine
from zenrl.learner.stats import RunStats


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def progress_output(monkeypatch, stream: io.StringIO, bar: bool) -> str:
    """What two progress lines and their end print into ``stream``, with or without a bar shown elsewhere."""
    monkeypatch.delenv("ZENRL_TTY", raising=False)
    if bar:
        monkeypatch.setenv(BAR_ENV, "1")
    else:
        monkeypatch.delenv(BAR_ENV, raising=False)
    monkeypatch.setattr(sys, "stdout", stream)
    stats = RunStats(-100.0)
    line = ProgressLine(get_algorithm("ppo").config(steps=10_000), (("entropy", "entropy"),), stats,
                        SimpleNamespace(actors_alive={"0"}, silent_actors=lambda: []))
    for steps in (1024, 2048):
        stats.env_steps = steps
        line.print(line._last_line_at + 1.0)
    line.end()
    return stream.getvalue()


def test_a_terminal_redraws_one_line_a_pipe_gets_lines_and_a_bar_elsewhere_silences_them(monkeypatch):
    terminal = progress_output(monkeypatch, Terminal(), bar=False)
    assert terminal.count("\r[ppo]") == 2 and terminal.count("\n") == 1 and terminal.endswith("\n")
    assert "2,048 / 10,000 steps" in terminal
    pipe = progress_output(monkeypatch, io.StringIO(), bar=False)
    assert "\r" not in pipe and pipe.count("\n") == 2 and pipe.startswith("[ppo]     1,024 / 10,000 steps")
    assert progress_output(monkeypatch, Terminal(), bar=True) == ""
    assert progress_output(monkeypatch, io.StringIO(), bar=True) == ""


def test_in_a_notebook_train_shows_one_bar_instead_of_the_lines_and_the_result(tmp_path, monkeypatch, capsys):
    pytest.importorskip("tqdm")
    metrics_every(monkeypatch, 0.05)
    monkeypatch.setattr(zenrl.notebook, "in_notebook", lambda: True)  # outside a kernel, tqdm.auto draws as text
    monkeypatch.delenv(BAR_ENV, raising=False)
    run = zenrl.train("ppo", mode="inprocess", steps=4096, eval_episodes=1, progress_every=0.05,
                      run_dir=tmp_path / "run")
    out, err = capsys.readouterr()
    assert "[ppo]" not in out and "greedy evaluation" not in out  # no progress lines, no result block
    assert BAR_ENV not in os.environ  # put back as it was
    final = err.rsplit("\r", 1)[-1]
    assert run.summary["env_steps"] == 4096 and final.startswith("ppo seed 0: 100%") and "4.10k/4.10k" in final
    assert "greedy" in final and ("solved at" in final or "not solved" in final)
    assert err.count("ppo seed 0:") >= 3  # it moved as the run went
