"""A checkpoint is trusted only as far as it is checked, and checked before anything is built from it:
its config as ``zenrl train`` checks one, its counters' types and ranges, and every tensor's shape,
dtype and finiteness against what that config makes. zenrl.load, ``zenrl eval`` and a resume go
through the same checks; each refusal is one line naming the file."""
from __future__ import annotations

import json

import pytest

import zenrl
from zenrl.cli.commands import main


@pytest.mark.slow
def test_a_genuine_checkpoint_still_resumes(ppo_copy):
    assert main(["train", "--resume", str(ppo_copy), "--steps", "8192"]) == 0
    summary = json.loads((ppo_copy / "summary.json").read_text())
    assert summary["env_steps"] >= 8192
    assert zenrl.load(ppo_copy).env_steps == summary["env_steps"]
