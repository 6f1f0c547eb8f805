"""A student's own msgpack.py, gym.py or torch.py in the directory a run starts from never runs in
place of the real module: not in the ``zenrl`` command (nor ``python -m zenrl``), not in the learner
and actor processes it starts, not in a grid's pool workers."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.helpers import free_endpoint

SHADOWED = ("msgpack", "gym", "torch")
ZENRL = str(Path(sys.executable).with_name("zenrl"))  # the console script, as a user types it


def shadowing_directory(path: Path) -> Path:
    """A directory holding a msgpack.py, gym.py and torch.py that each leave a mark and exit 7."""
    path.mkdir()
    for name in SHADOWED:
        (path / f"{name}.py").write_text(
            f"import os\nopen(os.path.join({str(path)!r}, '{name}.ran'), 'w').close()\n"
            f"print('the shadowing {name}.py ran', flush=True)\nos._exit(7)\n")
    return path


def marks(path: Path) -> list[str]:
    return sorted(p.name for p in path.glob("*.ran"))


@pytest.mark.slow
@pytest.mark.parametrize("zenrl", [[ZENRL], [sys.executable, "-m", "zenrl"]], ids=["zenrl", "python -m zenrl"])
def test_a_processes_run_started_beside_shadowing_modules_never_imports_them(tmp_path, zenrl):
    cwd = shadowing_directory(tmp_path / "student")
    run_dir = tmp_path / "run"
    done = subprocess.run([*zenrl, "train", "--algo", "ppo", "--mode", "processes", "--steps", "2048",
                           "--batch-steps", "512", "--minibatch-size", "256", "--eval-episodes", "1",
                           "--listen", free_endpoint(), "--run-dir", str(run_dir), "--progress-every", "0"],
                          cwd=cwd, capture_output=True, text=True, timeout=240, stdin=subprocess.DEVNULL)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    assert marks(cwd) == [] and "shadowing" not in done.stdout + done.stderr
    assert json.loads((run_dir / "summary.json").read_text())["env_steps"] >= 2048


@pytest.mark.slow
def test_a_grid_started_beside_shadowing_modules_never_imports_them(tmp_path):
    cwd = shadowing_directory(tmp_path / "student")
    done = subprocess.run([ZENRL, "compare", "--algos", "ppo", "--seeds", "1", "--steps", "1024", "--jobs", "1",
                           "--out", str(tmp_path / "grid")], cwd=cwd, capture_output=True, text=True, timeout=240,
                          stdin=subprocess.DEVNULL)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    assert marks(cwd) == [] and (tmp_path / "grid" / "table.md").exists()
