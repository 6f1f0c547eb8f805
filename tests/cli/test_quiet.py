"""--quiet and quiet=True: nothing on stdout, only errors and warnings on stderr, in every mode and role."""
from __future__ import annotations

import io
import sys

import pytest

import zenrl
from zenrl.cli.commands import main
from zenrl.launch.quiet import MOST_PENDING, ProblemsOnly, quiet_output


def test_only_errors_warnings_and_tracebacks_pass_a_quiet_stderr():
    out = io.StringIO()
    stream = ProblemsOnly(out)
    stream.write("zenrl: run x in-process, 1 actor loop(s)\n[ppo] 1,024 / 4,096 steps\r[ppo] 2,048 / 4,096")
    stream.write(" steps\nzenrl learner: error: the disk is full\nzenrl: warning: not locked\nzenrl: actor 0 ")
    stream.write("exited (code 1); restarting\nTraceback (most recent call last):\n  File \"x.py\", line 1\n")
    stream.write("RuntimeError: boom\nafter the traceback\nzenrl: error: the last line without a newline")
    stream.close_line()
    assert out.getvalue().splitlines() == [
        "zenrl learner: error: the disk is full", "zenrl: warning: not locked", "Traceback (most recent call last):",
        '  File "x.py", line 1', "RuntimeError: boom", "zenrl: error: the last line without a newline"]
    stream.write("x" * (3 * MOST_PENDING))  # output without a newline is not kept without bound
    assert len(stream.pending) <= MOST_PENDING


def test_quiet_output_drops_stdout_and_restores_both_streams(capsys):
    with quiet_output():
        print("progress")
        print("zenrl: error: kept", file=sys.stderr)
    with quiet_output(False):
        print("shown")
    captured = capsys.readouterr()
    assert captured.out == "shown\n" and captured.err == "zenrl: error: kept\n"


def test_a_quiet_command_still_prints_its_one_line_error(capsys, tmp_path):
    assert main(["train", "--quiet", "--gamma", "2", "--run-dir", str(tmp_path / "run")]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err == "zenrl: error: --gamma must be in (0, 1], got 2.0\n"
    with pytest.raises(zenrl.ConfigError, match="quiet must be True or False, got 0"):
        zenrl.train(quiet=0)
    assert not (tmp_path / "run").exists()
