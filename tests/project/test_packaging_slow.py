"""zenrl installs as one import package, ``zenrl``, and nothing else."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from tests.project.test_packaging import BIN

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """A wheel built from a copy of the source tree (building in place would leave build/ behind)."""
    source = tmp_path_factory.mktemp("source") / "zenrl"
    shutil.copytree(REPO, source, ignore=shutil.ignore_patterns(
        ".git", ".venv", "runs", "reports", "build", "*.egg-info", "__pycache__", ".pytest_cache", ".hypothesis"))
    dist = tmp_path_factory.mktemp("dist")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(dist), str(source)],
                   check=True, capture_output=True, timeout=300)
    (built,) = dist.glob("zenrl-*.whl")
    return built


@pytest.mark.slow
def test_the_wheel_holds_exactly_one_top_level_import_name(wheel):
    with zipfile.ZipFile(wheel) as archive:
        names = archive.namelist()
        top_level = next(n for n in names if n.endswith(".dist-info/top_level.txt"))
        declared = archive.read(top_level).decode().split()
    tops = {name.split("/")[0] for name in names if not name.split("/")[0].endswith(".dist-info")}
    assert tops == {"zenrl"}
    assert declared == ["zenrl"]
    for sub in ("actors", "algos", "cli", "launch", "learner", "protocol"):
        assert f"zenrl/{sub}/__init__.py" in names


@pytest.mark.slow
def test_a_regular_install_imports_and_runs_from_its_own_files(wheel, tmp_path):
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(target), str(wheel)],
                   check=True, capture_output=True, timeout=300)
    env = {**os.environ, "PYTHONPATH": str(target)}
    # Run from an empty folder, so that neither the source tree nor the editable install can answer first.
    found = subprocess.run([sys.executable, "-c", "import zenrl.actors.acrobot as m, zenrl; "
                            "print(m.__file__); print(zenrl.__version__)"],
                           cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert found.returncode == 0, found.stderr
    module_file, version = found.stdout.split()
    assert Path(module_file).is_relative_to(target)
    assert version != "0+unknown"
    shown = subprocess.run([sys.executable, "-m", "zenrl", "--version"], cwd=tmp_path, env=env, capture_output=True,
                           text=True, timeout=120)
    assert shown.returncode == 0 and shown.stdout.strip() == f"zenrl {version}"


@pytest.mark.slow
def test_foreign_launch_and_protocol_modules_earlier_on_the_path_do_not_break_the_command(tmp_path):
    # ROS 2 has a `launch` package, and a user may well have a `protocol.py` of their own.
    (tmp_path / "launch").mkdir()
    (tmp_path / "launch" / "__init__.py").write_text("raise ImportError('this is a foreign launch package')\n")
    (tmp_path / "protocol.py").write_text("raise ImportError('this is a foreign protocol module')\n")
    (tmp_path / "algos.py").write_text("raise ImportError('this is a foreign algos module')\n")
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    for command in ([str(BIN / "zenrl"), "--help"], [sys.executable, "-m", "zenrl", "--help"],
                    [str(BIN / "zenrl"), "train", "--algo", "dqn", "--help"]):
        result = subprocess.run(command, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
        assert result.returncode == 0, (command, result.stderr)
        assert "train" in result.stdout and "foreign" not in result.stdout + result.stderr
