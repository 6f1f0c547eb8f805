"""Supervised multi-process runs: restarts, signals, resume, live metrics subscribers, eval."""
from __future__ import annotations

import json

import pytest

from zenrl.cli.commands import main


def test_resume_refuses_flags_and_a_directory_without_checkpoint(tmp_path, capsys):
    assert main(["train", "--resume", str(tmp_path), "--seed", "3"]) == 2
    assert "--resume continues a run with its own config" in capsys.readouterr().err
    assert main(["train", "--resume", str(tmp_path)]) == 2
    assert "not a run directory (no config.json)" in capsys.readouterr().err
    (tmp_path / "config.json").write_text("{}\n")
    assert main(["train", "--resume", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "no checkpoint.pt yet" in err and "nothing to resume" in err


def test_eval_command_prints_a_line_and_json(tmp_path, capsys):
    run_dir = tmp_path / "run"
    assert main(["train", "--mode", "inprocess", "--steps", "5000", "--eval-episodes", "0", "--run-dir", str(run_dir),
                 "--progress-every", "0"]) == 0
    capsys.readouterr()
    assert main(["eval", str(run_dir), "--episodes", "4", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["episodes"] == 4 and result["min"] <= result["mean"] <= result["max"] and result["env_steps"] >= 5000
    assert main(["eval", str(run_dir / "checkpoint.pt"), "--episodes", "2"]) == 0
    assert "greedy return" in capsys.readouterr().out
    assert main(["eval", str(tmp_path / "missing")]) == 2
    with pytest.raises(SystemExit):
        main(["eval"])
