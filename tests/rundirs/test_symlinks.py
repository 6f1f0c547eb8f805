"""A symlink planted in a run directory never makes zenrl write outside it: the lock refuses a .lock that
is not a regular file, and every other file a run or ``zenrl plot`` writes is written to a temporary file
and renamed over the link, which replaces the link and leaves what it points to as it was."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

from tests.helpers import TINY_FLAGS
from zenrl.cli.commands import main
from zenrl.launch.errors import TrainingError
from zenrl.launch.runlock import LOCK_FILE, RunLock


def victim(outside: Path, name: str, data: bytes = b"someone else's file\n") -> Path:
    outside.mkdir(exist_ok=True)
    path = outside / f"victim-{name}"
    path.write_bytes(data)
    return path


def one_error(capsys) -> str:
    err = capsys.readouterr().err
    errors = [line for line in err.splitlines() if "error:" in line]
    assert "Traceback" not in err and len(errors) == 1, err
    return errors[0]


def test_a_lock_symlink_in_a_fresh_run_dir_is_refused_and_its_target_left_alone(tmp_path, capsys):
    target = victim(tmp_path / "outside", "lock")
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / LOCK_FILE).symlink_to(target)
    assert main(["train", "--algo", "ppo", *TINY_FLAGS, "--run-dir", str(run_dir)]) == 2
    assert "is a symbolic link, not the regular file a run's lock is" in one_error(capsys)
    assert target.read_bytes() == b"someone else's file\n"
    assert [p.name for p in run_dir.iterdir()] == [LOCK_FILE] and (run_dir / LOCK_FILE).is_symlink()


@pytest.mark.parametrize("kind", ["directory", "fifo", "hard link"])
def test_a_lock_that_is_no_regular_file_is_refused_without_blocking(tmp_path, kind):
    path = tmp_path / "run" / LOCK_FILE
    path.parent.mkdir()
    target = victim(tmp_path / "outside", "lock")
    {"directory": path.mkdir, "fifo": lambda: os.mkfifo(path), "hard link": lambda: os.link(target, path)}[kind]()
    with pytest.raises(TrainingError, match="other hard link" if kind == "hard link" else "not the regular file"):
        RunLock().try_acquire(path.parent)
    assert target.read_bytes() == b"someone else's file\n"


def test_a_lock_symlink_in_a_run_to_resume_is_refused_and_its_target_left_alone(ppo_copy, tmp_path, capsys):
    target = victim(tmp_path / "outside", "lock")
    (ppo_copy / LOCK_FILE).symlink_to(target)
    before = {p.name: p.read_bytes() for p in ppo_copy.iterdir() if p.is_file() and not p.is_symlink()}
    assert main(["train", "--resume", str(ppo_copy), "--steps", "8192"]) == 2
    assert "symbolic link" in one_error(capsys)
    assert target.read_bytes() == b"someone else's file\n"
    assert {p.name: p.read_bytes() for p in ppo_copy.iterdir() if p.is_file() and not p.is_symlink()} == before
