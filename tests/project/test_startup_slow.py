"""What the command line and ``import zenrl`` load: the help of every command, the version, the algorithm
registry and the supervisor of a processes-mode run import no torch (nor Gymnasium, pandas or
matplotlib where the command needs none), and torch loads as soon as a network is built.

Each check runs in a fresh interpreter, whose ``sys.modules`` says what was imported. How long these
take is measured by bench/startup.py, not here.
"""
from __future__ import annotations

import json

import pytest

from tests.project.test_startup import fresh_interpreter


@pytest.mark.slow
def test_the_supervisor_of_a_processes_run_imports_no_torch(tmp_path):
    """``zenrl train`` in processes mode: the learner and the actor import torch in their interpreters, the
    command that supervises them never does."""
    run_dir = tmp_path / "run"
    found = fresh_interpreter(f"""
        import json, sys
        from zenrl.cli.commands import main
        code = main(["train", "--algo", "ppo", "--mode", "processes", "--steps", "4096", "--eval-episodes", "1",
                     "--progress-every", "0", "--checkpoint-every", "0", "--run-dir", {str(run_dir)!r}])
        loaded = [m for m in ("torch", "pandas", "matplotlib") if m in sys.modules]
        print(json.dumps({{"code": code, "loaded": loaded}}))
    """, timeout_s=240)
    assert found["code"] == 0
    assert json.loads((run_dir / "summary.json").read_text())["env_steps"] >= 4096  # it trained, in other processes
    assert found["loaded"] == []
