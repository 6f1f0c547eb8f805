"""A grid run again on its --out reads its finished runs' files as every other command does: a
summary.json or metrics.csv no finished run writes is refused in one line naming it, before any run
starts; a run stopped before its end is kept aside and run again."""
from __future__ import annotations

import json

import pytest

from tests.helpers import TINY_FLAGS
from zenrl.cli.commands import main


@pytest.mark.slow
def test_a_grid_keeps_a_stopped_run_aside_and_runs_it_again(grid_out, capsys):
    run_dir = grid_out / "runs" / "ppo-seed0"
    summary = json.loads((run_dir / "summary.json").read_text())
    (run_dir / "summary.json").write_text(json.dumps({**summary, "stopped_by": "SIGINT"}))
    kept = (run_dir / "summary.json").read_bytes()
    assert main(["compare", "--algos", "ppo", "--seeds", "1", "--out", str(grid_out), *TINY_FLAGS[:2],
                 "--steps", "4096"]) == 0
    assert "was stopped before its end: kept as ppo-seed0.stopped-1, run again" in capsys.readouterr().out
    assert (grid_out / "runs" / "ppo-seed0.stopped-1" / "summary.json").read_bytes() == kept
    assert json.loads((run_dir / "summary.json").read_text())["stopped_by"] is None
