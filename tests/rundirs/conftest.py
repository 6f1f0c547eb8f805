"""The fixtures the rundirs tests share."""
from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

from tests.rundirs.test_disk_full import Disk


@pytest.fixture
def disk(tmp_path, monkeypatch):
    if not Path("/proc/self/fd").is_dir():
        pytest.skip("needs /proc/self/fd to tell which file a write goes to")
    disk = Disk(tmp_path / "run")
    monkeypatch.setattr(os, "write", disk.write)
    monkeypatch.setattr(os, "open", disk.open)
    return disk


@pytest.fixture
def grid_out(finished_runs, tmp_path) -> Path:
    """The --out of ``zenrl compare --algos ppo --seeds 1`` whose one run is the finished tiny PPO run."""
    shutil.copytree(finished_runs["ppo"], tmp_path / "out" / "runs" / "ppo-seed0")
    return tmp_path / "out"
