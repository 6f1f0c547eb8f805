"""bench/quality.py --paired: the statistics of per-seed differences, the arms, and one tiny paired run."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]  # bench/ runs from here, as python -m bench.quality


@pytest.mark.slow
def test_a_tiny_paired_run_reports_both_arms_on_the_same_seeds(tmp_path):
    tiny = "steps=2048 envs_per_actor=4 eval_episodes=2"
    out = tmp_path / "paired"
    command = [sys.executable, "-m", "bench.quality", "--paired", tiny, f"{tiny} ent_coef=0.0", "--algos",
               "reinforce", "--seeds", "2", "--mode", "inprocess", "--out", str(out), "--timeout", "120"]
    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    runs = sorted(p.name for p in (out / "reinforce" / "runs").iterdir())
    assert runs == ["reinforce_A-seed0", "reinforce_A-seed1", "reinforce_B-seed0", "reinforce_B-seed1"]
    for name in runs:
        config = json.loads((out / "reinforce" / "runs" / name / "config.json").read_text())
        assert config["steps"] == 2048 and config["ent_coef"] == (0.0 if "_B-" in name else 0.01)
    report = (out / "paired.md").read_text()
    assert "| greedy eval | IQM(B) - IQM(A) | 2/2 |" in report and "ent_coef=0.0" in report
    # a second time, every run is finished already: nothing runs again, the report is the same
    again = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert (out / "paired.md").read_text() == report
