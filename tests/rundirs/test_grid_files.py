"""A grid run again on its --out reads its finished runs' files as every other command does: a
summary.json or metrics.csv no finished run writes is refused in one line naming it, before any run
starts; a run stopped before its end is kept aside and run again."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

import zenrl
from zenrl.algos import get_algorithm
from zenrl.cli.commands import main
from zenrl.launch import grid_runs
from zenrl.launch.grid_runs import GridRunFailed, GridRuns
from zenrl.learner.run_files import RunFileError


def compare_error(out: Path, capsys) -> str:
    assert main(["compare", "--algos", "ppo", "--seeds", "1", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    return err.strip()


def cut_short(path: Path) -> None:
    path.write_text(path.read_text()[:15])


def only_solved(path: Path) -> None:
    path.write_text('{"solved": true}')


def headerless(path: Path) -> None:
    path.write_text("".join(path.read_text().splitlines(keepends=True)[1:]))


@pytest.mark.parametrize("name, spoil, says", [
    ("summary.json", cut_short, "bad JSON at line"),
    ("summary.json", only_solved, "no finished run's summary"),
    ("metrics.csv", headerless, "its header is not a run's"),
])
def test_a_grid_refuses_a_finished_runs_bad_file_in_one_line_naming_it(grid_out, capsys, name, spoil, says):
    path = grid_out / "runs" / "ppo-seed0" / name
    spoil(path)
    before = sorted(p.name for p in grid_out.iterdir())
    err = compare_error(grid_out, capsys)
    assert str(path) in err and says in err, err
    assert sorted(p.name for p in grid_out.iterdir()) == before  # no report, nothing run


def test_zenrl_compare_refuses_a_summary_without_what_the_report_needs(grid_out):
    only_solved(grid_out / "runs" / "ppo-seed0" / "summary.json")
    with pytest.raises(RunFileError, match=r"ppo-seed0/summary.json: it has no stopped_by"):
        zenrl.compare(["ppo"], seeds=1, out=grid_out)


def test_a_grid_reports_its_finished_runs_without_running_them(grid_out, capsys):
    assert main(["compare", "--algos", "ppo", "--seeds", "1", "--out", str(grid_out)]) == 0
    assert "1 finished already, 0 to run" in capsys.readouterr().out
    assert (grid_out / "table.md").is_file()


class FakeChild:
    """A ``zenrl train`` child that has exited with ``returncode``, having said ``err``."""
    pid = 0

    def __init__(self, returncode: int, err: bytes):
        self.returncode, self.err = returncode, err

    def communicate(self):
        return b"", self.err


def run_with_child(monkeypatch, run_dir: Path, returncode: int, err: bytes) -> GridRunFailed:
    """GridRunFailed of a grid's run in ``run_dir`` whose child exits with ``returncode``, saying ``err``."""
    monkeypatch.setattr(grid_runs.subprocess, "Popen", lambda *a, **k: FakeChild(returncode, err))
    cfg = get_algorithm("ppo").config(run_dir=str(run_dir), mode="inprocess")
    with GridRuns(1) as runs, pytest.raises(GridRunFailed) as failed:
        runs.submit(cfg).result()
    return failed.value


def test_a_failed_grid_run_prints_what_its_last_line_says_is_above(monkeypatch, tmp_path, capsys):
    said = b"zenrl learner: error: the first line\nzenrl: error: the learner exited (its error is above)\n"
    failed = run_with_child(monkeypatch, tmp_path / "run", 2, said)
    assert str(failed).endswith("the learner exited (its error is above)")
    assert "zenrl learner: error: the first line" in capsys.readouterr().err


def test_a_grid_runs_bad_summary_fails_that_run_in_one_line(monkeypatch, tmp_path):
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "summary.json").write_text('{"solved": true}')
    failed = run_with_child(monkeypatch, tmp_path / "run", 0, b"")
    assert f"{tmp_path / 'run' / 'summary.json'}: it has no stopped_by" in str(failed)


@pytest.mark.parametrize("exitcode, says", [
    (-9, "the learner was killed by SIGKILL before it listened on tcp/x:1"),
    (1, "the learner exited with code 1 before it listened on tcp/x:1 (its error is above)"),
])
def test_a_learner_that_never_listened_says_its_error_is_above_only_when_it_said_one(tmp_path, exitcode, says):
    from types import SimpleNamespace

    from zenrl.launch.errors import TrainingError
    from zenrl.launch.supervisor import Supervisor
    supervisor = Supervisor.__new__(Supervisor)  # only what _check_learner reads
    supervisor.cfg, supervisor.listening, supervisor.listen = SimpleNamespace(run_dir=str(tmp_path)), False, "tcp/x:1"
    with pytest.raises(TrainingError) as refused:
        supervisor._check_learner(SimpleNamespace(exitcode=exitcode))
    assert str(refused.value).endswith(says), refused.value


def test_a_grid_leaves_a_stopped_run_in_use_where_it_is(grid_out, capsys):
    from zenrl.launch.runlock import RunLock
    run_dir = grid_out / "runs" / "ppo-seed0"
    summary = json.loads((run_dir / "summary.json").read_text())
    (run_dir / "summary.json").write_text(json.dumps({**summary, "stopped_by": "SIGINT"}))
    lock = RunLock()
    assert lock.try_acquire(run_dir)  # as a resume of it would hold it
    try:
        err = compare_error(grid_out, capsys)
    finally:
        lock.release()
    assert f"--out {run_dir}: in use by" in err, err
    assert sorted(p.name for p in (grid_out / "runs").iterdir()) == ["ppo-seed0"]
