"""A run directory in use is locked: a second run, resume or overwrite of it is refused, naming the
holder's pid, with nothing in the directory changed; the lock goes with its holder, even one killed
with SIGKILL; readers need no lock."""
from __future__ import annotations

import errno
import fcntl
import os
from pathlib import Path

import pytest

from tests.helpers import race
from zenrl.algos import get_algorithm
from zenrl.launch import rundir, runlock
from zenrl.launch.errors import TrainingError
from zenrl.launch.rundir import prepare
from zenrl.launch.runlock import RunLock


def test_two_prepares_racing_for_one_directory_cannot_both_succeed(tmp_path):
    for attempt in range(5):
        run_dir = tmp_path / f"run{attempt}"
        locks = [RunLock(), RunLock()]

        def claim(lock: RunLock):
            def call() -> str:
                prepare(get_algorithm("ppo").config(mode="inprocess", run_dir=str(run_dir), run_id=f"race{attempt}"),
                        lock=lock)
                return "claimed"
            return call

        outcomes = race([claim(lock) for lock in locks], TrainingError)
        assert outcomes.count("claimed") == 1 and len(outcomes) == 2, outcomes
        refused = next(outcome for outcome in outcomes if outcome != "claimed")
        assert f"in use by pid {os.getpid()}" in refused or "holds a run already" in refused, outcomes
        for lock in locks:
            lock.release()
        assert sorted(p.name for p in run_dir.iterdir()) == ["config.json"]


def test_a_refused_claim_removes_the_directory_it_made(tmp_path, capsys, monkeypatch):
    run_dir = tmp_path / "new" / "run"
    monkeypatch.setattr(rundir, "_check_and_write", lambda *_: (_ for _ in ()).throw(TrainingError("refused")))
    with pytest.raises(TrainingError, match="refused"):
        prepare(get_algorithm("ppo").config(mode="inprocess", run_dir=str(run_dir)))
    assert list(tmp_path.iterdir()) == []


class NoLocks:
    """fcntl on a file system without locks (some network file systems)."""
    LOCK_EX, LOCK_NB = fcntl.LOCK_EX, fcntl.LOCK_NB

    @staticmethod
    def flock(_fd, _how):
        raise OSError(errno.ENOLCK, os.strerror(errno.ENOLCK))


@pytest.mark.parametrize("where, fake, message", [("windows", None, "this platform has no fcntl file locks, so"),
                                                  ("no-lock fs", NoLocks, "its file system has no file locks")])
def test_where_there_are_no_locks_a_run_says_its_directory_is_not_locked(tmp_path, monkeypatch, capsys, where,
                                                                        fake, message):
    monkeypatch.setattr(runlock, "fcntl", fake)
    with RunLock() as lock:
        cfg = prepare(get_algorithm("ppo").config(mode="inprocess", run_dir=str(tmp_path / "run")), lock=lock)
    assert sorted(p.name for p in Path(cfg.run_dir).iterdir()) == ["config.json"]
    assert message in capsys.readouterr().err
