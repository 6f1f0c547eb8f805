"""A full disk, or a run directory made read-only, mid-run: the learner says so in one line per file
and reason, trains on, retries what it can at the next period, and ends with one line naming what it
could not write (the summary written if it can be), never a traceback. The disk fills in the tests by
a write that fails as the system's does (os.write and os.open raising ENOSPC or EROFS for the run
directory's files), so they need no root; a processes-mode run meets a real limit (RLIMIT_FSIZE)."""
from __future__ import annotations

import errno
import json
import os
import resource
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from tests.helpers import TINY_FLAGS
from tests.rundirs.test_disk_full import said
from zenrl.cli.commands import main
from zenrl.learner.checkpoint_writer import CheckpointWriter
from zenrl.learner.metrics_file import check_metrics
from zenrl.learner.metrics_log import MetricsLog

RUN = [*TINY_FLAGS, "--algo", "ppo", "--steps", "24000", "--checkpoint-every", "0.05", "--visited-sample", "500"]


def fill_after_checkpoints(monkeypatch, schedule) -> list[int]:
    """Call ``schedule(n, checkpoints)`` after the learner's n-th periodic checkpoint; returns the env
    steps of each checkpoint that was written."""
    written = []
    real = CheckpointWriter.save

    def save(self):
        ok = real(self)
        if ok:
            written.append(self.stats.env_steps)
        schedule(len(written) if ok else -1, self)
        return ok
    monkeypatch.setattr(CheckpointWriter, "save", save)
    return written


def counted_rows(monkeypatch) -> list[int]:
    rows = [0]
    real = MetricsLog.write

    def write(self, row):
        rows[0] += 1
        real(self, row)
    monkeypatch.setattr(MetricsLog, "write", write)
    return rows


@pytest.mark.slow
def test_a_disk_that_fills_and_frees_mid_run_costs_no_row_and_the_run_finishes(disk, monkeypatch, capsys):
    failed = []

    def schedule(n, _checkpoints):
        if n == 1:
            disk.full = True
        elif n == -1:
            failed.append(n)
            if len(failed) == 3:  # three checkpoints have failed: the disk frees
                disk.full = False
    checkpoints = fill_after_checkpoints(monkeypatch, schedule)
    rows = counted_rows(monkeypatch)
    run_dir = Path(disk.run_dir)
    assert main(["train", *RUN, "--run-dir", str(run_dir)]) == 0
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(failed) >= 3 and len(checkpoints) >= 3 and disk.refused > 0
    failing = said(err, "cannot write")
    assert failing and all("No space left on device" in line and str(run_dir) in line for line in failing)
    names = [line.split()[3] for line in failing]
    assert len(names) == len(set(names)), failing  # once per file and reason
    for name in names:
        assert len(said(err, f"zenrl: {name} in {run_dir} is written again")) == 1, err
    summary = json.loads((run_dir / "summary.json").read_text())
    checkpoint = torch.load(run_dir / "checkpoint.pt", weights_only=True)
    assert checkpoint["counters"]["env_steps"] == summary["env_steps"]
    text = (run_dir / "metrics.csv").read_text()
    assert text.count("\n") == rows[0] + 1  # every row logged, the header, no row cut or lost
    assert not list(run_dir.glob(".*.tmp"))


@pytest.mark.slow
def test_a_disk_full_to_the_end_is_one_line_and_the_last_checkpoint_stays(disk, monkeypatch, capsys):
    def schedule(n, _checkpoints):
        if n == 2:
            disk.full = True
    checkpoints = fill_after_checkpoints(monkeypatch, schedule)
    run_dir = Path(disk.run_dir)
    assert main(["train", *RUN, "--run-dir", str(run_dir)]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    final = said(err, "zenrl: error:")
    assert len(final) == 1, err
    assert f"{run_dir}: could not write" in final[0] and "No space left on device" in final[0]
    assert "summary.json (No space left on device)" in final[0]
    assert f"checkpoint.pt there holds the run at {checkpoints[1]:,} env steps" in final[0]
    assert not (run_dir / "summary.json").exists()
    checkpoint = torch.load(run_dir / "checkpoint.pt", weights_only=True)  # the last one written, whole
    assert checkpoint["counters"]["env_steps"] == checkpoints[1]
    check_metrics(run_dir / "metrics.csv", tuple((run_dir / "metrics.csv").read_text().splitlines()[0].split(",")))
    assert not list(run_dir.glob(".*.tmp"))
    monkeypatch.undo()  # room again: the run continues from that checkpoint
    assert main(["train", "--resume", str(run_dir)]) == 0
    assert json.loads((run_dir / "summary.json").read_text())["env_steps"] >= 24_000


@pytest.mark.slow
def test_when_only_the_large_files_do_not_fit_the_summary_is_still_written(disk, monkeypatch, capsys):
    """The run is finished (its summary says so) while its checkpoint is older: the line says what a resume
    takes then, --steps above the checkpoint's env steps, and that resume trains on."""
    def schedule(n, _checkpoints):
        if n == 1:
            disk.full, disk.only = True, ("checkpoint.pt", "visited.npz")
    checkpoints = fill_after_checkpoints(monkeypatch, schedule)
    run_dir = Path(disk.run_dir)
    assert main(["train", *RUN, "--run-dir", str(run_dir)]) == 2
    err = capsys.readouterr().err
    final = said(err, "error:")
    assert "Traceback" not in err and len(final) == 1
    assert "checkpoint.pt (No space left on device), visited.npz (No space left on device); summary.json is " \
           "written" in final[0]
    assert final[0].endswith(f"the run is finished: zenrl train --resume {run_dir} --steps N, with N above "
                             f"{checkpoints[0]:,}, trains on from its checkpoint.pt")
    assert json.loads((run_dir / "summary.json").read_text())["env_steps"] >= 24_000
    monkeypatch.undo()
    assert main(["train", "--resume", str(run_dir)]) == 2  # as the line says: not without --steps
    assert "already finished" in capsys.readouterr().err
    assert main(["train", "--resume", str(run_dir), "--steps", str(checkpoints[0] + 4096)]) == 0


def running_as_root() -> bool:
    return hasattr(os, "geteuid") and os.geteuid() == 0


@pytest.mark.slow
@pytest.mark.parametrize("how", ["chmod", "read-only mount"])
def test_a_run_directory_made_read_only_mid_run_is_one_line_per_file_and_one_at_the_end(disk, monkeypatch,
                                                                                         capsys, how):
    """chmod a-w stops new files, while metrics.csv, open already, takes its rows; a read-only mount
    stops both. Root writes through any mode, so there the chmod is simulated too (EACCES on creating)."""
    run_dir = Path(disk.run_dir)
    reason = "Read-only file system" if how == "read-only mount" else "Permission denied"

    def schedule(n, _checkpoints):
        if n != 1:
            return
        if how == "read-only mount":
            disk.full = disk.readonly = True
            disk.errno = errno.EROFS
        elif running_as_root():
            disk.readonly, disk.errno = True, errno.EACCES
        else:
            run_dir.chmod(stat.S_IRUSR | stat.S_IXUSR)
    checkpoints = fill_after_checkpoints(monkeypatch, schedule)
    try:
        assert main(["train", *RUN, "--run-dir", str(run_dir)]) == 2
    finally:
        run_dir.chmod(0o755)
    err = capsys.readouterr().err
    assert "Traceback" not in err
    failing = said(err, "cannot write")
    assert failing and all(reason in line for line in failing), err
    assert len(failing) == len({line.split()[3] for line in failing})
    final = said(err, "zenrl: error:")
    assert len(final) == 1 and f"summary.json ({reason})" in final[0], err
    assert ("metrics.csv" in final[0]) == (how == "read-only mount")
    assert torch.load(run_dir / "checkpoint.pt", weights_only=True)["counters"]["env_steps"] == checkpoints[0]
    if how == "chmod":  # every row up to the end is in metrics.csv
        assert (run_dir / "metrics.csv").read_text().splitlines()[-1].split(",")[2] == f"{24_576}"


@pytest.mark.slow
def test_a_processes_mode_learner_that_meets_a_real_file_size_limit_says_one_line(tmp_path):
    """RLIMIT_FSIZE makes the system refuse the checkpoint (EFBIG), as a full disk would: the learner
    process says what it could not write, and the command ends with its result, without a traceback."""
    run_dir = tmp_path / "run"
    limit = 64 << 10  # below a checkpoint's size, above config.json's, metrics.csv's and summary.json's

    def limit_file_size():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    result = subprocess.run([sys.executable, "-m", "zenrl", "train", "--algo", "ppo", "--mode", "processes",
                             "--steps", "8192", "--eval-episodes", "1", "--progress-every", "0",
                             "--visited-sample", "100", "--run-dir", str(run_dir)],
                            capture_output=True, text=True, timeout=240, preexec_fn=limit_file_size)
    assert result.returncode == 2, result.stdout + result.stderr
    assert "Traceback" not in result.stderr, result.stderr
    errors = said(result.stderr, "error:")  # the learner's line, and none of the supervisor's after it
    assert len(errors) == 1 and errors[0].startswith("zenrl learner: error:"), result.stderr
    assert "could not write checkpoint.pt (File too large)" in errors[0]
    assert "summary.json is written" in errors[0]
    assert errors[0].endswith(f"there is no checkpoint.pt in {run_dir}, so there is nothing to resume")
    assert json.loads((run_dir / "summary.json").read_text())["env_steps"] >= 8192
    assert not (run_dir / "checkpoint.pt").exists() and not list(run_dir.glob(".*.tmp"))


@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.root(checks="a run on a real full disk (a 400 KB tmpfs) ends with one line whose hint a resume follows")
def test_a_run_on_a_tiny_tmpfs_ends_with_one_line_whose_hint_a_resume_follows(tmp_path):
    """The issue's case, in a mount namespace of its own: the checkpoint fits, visited.npz does not. The
    summary is written, so the run is finished: the line says a resume needs --steps above the checkpoint,
    and the resume the line gives trains on (it meets the same full disk and says so, but not that the
    run is finished)."""
    if shutil.which("unshare") is None:
        pytest.skip("no unshare (util-linux) to mount a tmpfs in a namespace of its own")
    mount, run_dir = tmp_path / "mnt", tmp_path / "mnt" / "run"
    mount.mkdir()
    zenrl = f"{sys.executable} -m zenrl train"
    hinted = (f"{sys.executable} -c \"import re, sys; print(int(re.search(r'with N above ([0-9,]+)', "
              f"open(sys.argv[1]).read()).group(1).replace(',', '')) + 4096)\" {tmp_path}/first.err")
    script = "\n".join([
        f"mount -t tmpfs -o size=400k tmpfs {mount} || exit 99",
        f"{zenrl} --algo ppo --steps 40000 --eval-episodes 1 --progress-every 0 --checkpoint-every 1 "
        f"--run-dir {run_dir} 2>{tmp_path}/first.err; echo $? >{tmp_path}/first.code",
        f"steps=$({hinted}) || exit 98",
        f"{zenrl} --resume {run_dir} --steps $steps 2>{tmp_path}/second.err; echo $? >{tmp_path}/second.code"])
    result = subprocess.run(["unshare", "-m", "sh", "-c", script], capture_output=True, text=True, timeout=540)
    first = (tmp_path / "first.err").read_text() if (tmp_path / "first.err").exists() else ""
    assert result.returncode == 0, (result.returncode, result.stderr, first)
    errors = said(first, "error:")
    assert (tmp_path / "first.code").read_text().strip() == "2" and len(errors) == 1, first
    assert "summary.json is written" in errors[0] and "the run is finished: zenrl train --resume" in errors[0]
    second = (tmp_path / "second.err").read_text()
    assert "Traceback" not in first + second
    assert "already finished" not in second, second  # the resume the line gives trains on
    assert (tmp_path / "second.code").read_text().strip() == "0" or "could not write visited.npz" in second, second
