"""Every setting is bounded before any file is written: integers by what torch, NumPy and msgpack hold
(the seed by what its derived actor seeds leave room for), and every size that allocates by what this
machine's memory holds. A refusal names the flag, the memory it would take and the limit."""
from __future__ import annotations

import json

import pytest

from tests.helpers import TINY_FLAGS
from zenrl.algos.fields import MAX_SEED
from zenrl.cli.commands import main


@pytest.mark.slow
def test_the_largest_seed_trains(tmp_path):
    """MAX_SEED is a real limit: its actors' seeds (seed * 100,003 + ...) still fit torch's generator."""
    assert main(["train", *TINY_FLAGS, "--seed", str(MAX_SEED), "--run-dir", str(tmp_path / "run")]) == 0
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["seed"] == MAX_SEED
