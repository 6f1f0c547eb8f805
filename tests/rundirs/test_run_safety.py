"""A user's run is never lost: refusals before any file is touched, signals that never interrupt the
final save, run files others can read, and one-line errors that name the file or flag."""
from __future__ import annotations

import os
import shutil
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.helpers import TINY_FLAGS as TINY
from tests.helpers import survivors
from zenrl.cli.commands import main
from zenrl.launch.errors import TrainingError
from zenrl.learner import run_files


def snapshot(run_dir: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(run_dir.iterdir()) if p.is_file()}


def error_of(capsys) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return err


# --- A. the user's data -----------------------------------------------------------------

@pytest.mark.slow
def test_a_directory_that_holds_a_run_is_refused_and_left_as_it_was(ppo_copy, capsys):
    before = snapshot(ppo_copy)
    assert main(["train", "--algo", "ppo", *TINY, "--run-dir", str(ppo_copy)]) == 2
    err = error_of(capsys)
    assert "holds a run already" in err and f"--resume {ppo_copy}" in err and "--overwrite" in err
    assert snapshot(ppo_copy) == before
    assert main(["train", "--algo", "ppo", *TINY, "--seed", "1", "--run-dir", str(ppo_copy), "--overwrite"]) == 0
    assert '"seed": 1' in (ppo_copy / "config.json").read_text()


def test_a_resume_that_cannot_work_touches_no_file(finished_runs, ppo_copy, capsys):
    shutil.copy(finished_runs["dqn"] / "checkpoint.pt", ppo_copy / "checkpoint.pt")  # another algorithm's checkpoint
    before = snapshot(ppo_copy)
    assert main(["train", "--resume", str(ppo_copy)]) == 2
    assert "'dqn' checkpoint" in error_of(capsys)
    assert snapshot(ppo_copy) == before


def test_a_resume_whose_checkpoint_has_other_shapes_touches_no_file(finished_runs, ppo_copy, capsys):
    config = (ppo_copy / "config.json").read_text().replace('"hidden": "64,64"', '"hidden": "32,32"')
    (ppo_copy / "config.json").write_text(config)
    before = snapshot(ppo_copy)
    assert main(["train", "--resume", str(ppo_copy)]) == 2
    assert "config.json differs from the run's checkpoint.pt in hidden ('32,32'; the checkpoint's '64,64')" \
        in error_of(capsys)
    assert snapshot(ppo_copy) == before


def test_a_garbage_row_in_metrics_is_named_and_nothing_is_touched(ppo_copy, capsys):
    lines = (ppo_copy / "metrics.csv").read_text().splitlines(keepends=True)
    fields = lines[1].count(",")
    lines.insert(2, "episode,oops" + ",x" * (fields - 1) + "\n")
    (ppo_copy / "metrics.csv").write_text("".join(lines))
    before = snapshot(ppo_copy)
    assert main(["train", "--resume", str(ppo_copy)]) == 2
    assert "metrics.csv, line 3: wall_s is 'oops'" in error_of(capsys)
    assert snapshot(ppo_copy) == before


@pytest.mark.parametrize("content, expected", [
    (b"", "not a readable zenrl checkpoint"),
    (os.urandom(4096), "not a readable zenrl checkpoint"),
    (None, "not a readable zenrl checkpoint"),  # None: the real one cut in half
    (b"my notes\n", "not a readable zenrl checkpoint (not the zip archive torch.save writes"),
])
def test_a_broken_checkpoint_is_one_line_for_resume_and_for_eval(ppo_copy, capsys, content, expected):
    path = ppo_copy / "checkpoint.pt"
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2] if content is None else content)
    before = snapshot(ppo_copy)
    for command in (["train", "--resume", str(ppo_copy)], ["eval", str(ppo_copy)], ["eval", str(path)],
                    ["plot", str(ppo_copy)]):
        assert main(command) == 2, command
        err = error_of(capsys)
        assert expected in err and str(path) in err and err.count("\n") == 1, (command, err)
        assert "Weights only" not in err, err  # torch's reason, about its loader, not about the file
    assert snapshot(ppo_copy) == before


def test_config_json_with_bad_json_or_wrong_types_names_the_file(ppo_copy, capsys):
    config = ppo_copy / "config.json"
    good = config.read_text()
    config.write_text(good.replace('"gamma": 0.99,', '"gamma": 0.99,,'))
    assert main(["train", "--resume", str(ppo_copy)]) == 2
    err = error_of(capsys)
    assert f"{config}: bad JSON at line" in err
    config.write_text(good.replace('"gamma": 0.99', '"gamma": "high"'))
    assert main(["train", "--resume", str(ppo_copy)]) == 2
    assert f"{config}: --gamma must be a number" in error_of(capsys)


def test_run_files_get_the_umasks_mode_and_the_directory_is_fsynced(tmp_path, monkeypatch):
    synced = []
    real_fsync = os.fsync
    monkeypatch.setattr(os, "fsync", lambda fd: (synced.append(stat.S_ISDIR(os.fstat(fd).st_mode)), real_fsync(fd)))
    old = os.umask(0o027)
    try:
        run_files.write_json(tmp_path / "a.json", {"x": 1})
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "a.json").stat().st_mode) == 0o640
    assert synced == [False, True]  # the file, then its directory after the rename
    assert [p.name for p in tmp_path.iterdir()] == ["a.json"]


def test_a_finished_runs_files_are_readable_by_others(finished_runs):
    for name in ("config.json", "summary.json", "checkpoint.pt", "visited.npz", "metrics.csv"):
        mode = stat.S_IMODE((finished_runs["ppo"] / name).stat().st_mode)
        assert mode & 0o044 == 0o044 & ~os.umask(os.umask(0)), (name, oct(mode))


# --- signals ------------------------------------------------------------------------------

def start_training(run_dir: Path, *flags: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "zenrl", "train", "--algo", "ppo", "--steps", "50000000",
                             "--eval-episodes", "5", "--run-dir", str(run_dir), *flags],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)


def wait_for_rows(run_dir: Path, timeout_s: float = 60) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        metrics = run_dir / "metrics.csv"
        if metrics.exists() and metrics.read_text().count("\n") > 3:
            return
        time.sleep(0.2)
    raise AssertionError(f"no training rows in {run_dir} after {timeout_s} s")


def assert_finished_cleanly(run_dir: Path, stopped_by: str) -> None:
    import json
    for name in ("checkpoint.pt", "summary.json", "visited.npz"):
        assert (run_dir / name).exists(), name
    assert not list(run_dir.glob(".*.tmp")), "a temporary file was left behind"
    assert json.loads((run_dir / "summary.json").read_text())["stopped_by"] == stopped_by


@pytest.mark.slow
def test_a_second_ctrl_c_does_not_interrupt_the_final_save(tmp_path):
    run_dir = tmp_path / "run"
    training = start_training(run_dir)
    try:
        wait_for_rows(run_dir)
        os.killpg(training.pid, signal.SIGINT)  # a terminal's Ctrl-C reaches the whole process group
        time.sleep(0.05)
        os.killpg(training.pid, signal.SIGINT)
        out, err = training.communicate(timeout=60)
    finally:
        training.kill()
    assert training.returncode == 130, err
    assert "still writing the checkpoint" in err and "Traceback" not in err
    assert_finished_cleanly(run_dir, "SIGINT")


@pytest.mark.slow
def test_a_third_signal_forces_the_exit_and_leaves_no_process_or_temporary_file(tmp_path):
    run_dir = tmp_path / "run"
    training = start_training(run_dir)
    try:
        wait_for_rows(run_dir)
        children = [int(p) for p in subprocess.run(["pgrep", "-P", str(training.pid)], capture_output=True,
                                                   text=True).stdout.split()]
        for _ in range(3):
            training.send_signal(signal.SIGINT)
            time.sleep(0.02)
        _, err = training.communicate(timeout=30)
    finally:
        training.kill()
    assert training.returncode == 130
    assert children and not survivors(children, timeout_s=10)
    assert not list(run_dir.glob(".*.tmp"))
    if "forced to stop" in err:  # said as a warning, which --quiet passes, and without claiming files are gone
        assert "warning: forced to stop" in err and "no final checkpoint" not in err, err


@pytest.mark.slow
def test_sigterm_stops_an_inprocess_run_as_ctrl_c_does(tmp_path):
    run_dir = tmp_path / "run"
    training = start_training(run_dir, "--mode", "inprocess")
    try:
        wait_for_rows(run_dir)
        training.send_signal(signal.SIGTERM)
        _, err = training.communicate(timeout=60)
    finally:
        training.kill()
    assert training.returncode == 130, err
    assert_finished_cleanly(run_dir, "SIGTERM")


@pytest.mark.slow
@pytest.mark.parametrize("sig, delay_s", [(signal.SIGTERM, 0.3), (signal.SIGINT, 1.0), (signal.SIGTERM, 2.5)])
def test_a_stop_in_the_first_seconds_is_quick_quiet_and_truthful(tmp_path, sig, delay_s):
    run_dir = tmp_path / "run"
    training = start_training(run_dir, "--mode", "processes")
    try:
        time.sleep(delay_s)
        children = [int(p) for p in subprocess.run(["pgrep", "-P", str(training.pid)], capture_output=True,
                                                   text=True).stdout.split()]
        started = time.monotonic()
        os.killpg(training.pid, sig)
        _, err = training.communicate(timeout=30)
        took = time.monotonic() - started
    finally:
        training.kill()
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert took < 8.0, f"took {took:.1f} s to stop"
    # An interpreter started early for the learner ends with the command, not when its imports are done
    assert not survivors(children, timeout_s=0.5 if "before starting" in err else 5.0), err
    # 143: SIGTERM came before there was anything to stop; -15: before the interpreter ran any of zenrl
    assert training.returncode in (130, 143, -15), err
    if "last checkpoint is in" in err or "--resume" in err:
        assert (run_dir / "checkpoint.pt").exists(), err


# --- D. clear errors ------------------------------------------------------------------------

@pytest.mark.parametrize("content, expected", [
    (None, "No such file or directory"),
    ("{ mode: ", "expected"),
    ('{ mode: "peer", not_a_zenoh_key: 1 }', "unknown field `not_a_zenoh_key`"),
])
def test_an_invalid_zenoh_config_is_refused_before_anything_starts(tmp_path, capsys, content, expected):
    path = tmp_path / "zenoh.json5"
    if content is not None:
        path.write_text(content)
    run_dir = tmp_path / "run"
    assert main(["train", "--algo", "ppo", "--run-dir", str(run_dir), "--zenoh-config", str(path)]) == 2
    err = error_of(capsys)
    assert f"--zenoh-config {path}" in err and expected in err and "--resume" not in err
    assert not run_dir.exists()


@pytest.mark.parametrize("where", ["/proc/zenrl-run", "/dev/null", "a file", "under a file"])
def test_a_run_dir_that_cannot_hold_a_run_is_refused(tmp_path, capsys, where):
    (tmp_path / "plain").write_text("not a directory\n")
    run_dir = {"a file": tmp_path / "plain", "under a file": tmp_path / "plain" / "run"}.get(where, where)
    assert main(["train", "--algo", "ppo", *TINY, "--run-dir", str(run_dir)]) == 2
    err = error_of(capsys)
    assert f"--run-dir {run_dir}" in err
    assert (tmp_path / "plain").read_text() == "not a directory\n"


def test_an_env_that_needs_a_missing_package_says_what_to_install(tmp_path, capsys):
    import importlib.util
    assert importlib.util.find_spec("Box2D") is None, "this test needs a machine without Box2D"
    assert main(["train", "--env-id", "LunarLander-v3", "--run-dir", str(tmp_path / "r")]) == 2
    err = error_of(capsys)
    assert "--env-id 'LunarLander-v3'" in err and "pip install" in err and "box2d" in err.lower()
    assert not (tmp_path / "r").exists()


def test_a_directory_of_other_files_is_never_a_run_dir(tmp_path, capsys):
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "notes.txt").write_text("mine\n")
    for extra in ([], ["--overwrite"]):
        assert main(["train", "--algo", "ppo", *TINY, "--run-dir", str(folder), *extra]) == 2
        assert "holds other files (notes.txt)" in error_of(capsys)
    assert [p.name for p in folder.iterdir()] == ["notes.txt"]


def test_a_run_that_never_wrote_a_checkpoint_is_offered_only_overwrite(tmp_path, capsys):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "config.json").write_text("{}\n")
    assert main(["train", "--algo", "ppo", *TINY, "--run-dir", str(run_dir)]) == 2
    err = error_of(capsys)
    assert "no checkpoint to resume; replace it with --overwrite" in err and "--resume" not in err
    assert main(["train", "--resume", str(tmp_path)]) == 2
    assert "not a run directory" in error_of(capsys)


@pytest.mark.parametrize("command", [["train", "--algo", "ppo", "--listen", "garbage"],
                                     ["watch", "x", "--connect", "garbage", "--duration", "1"],
                                     ["actor", "--run-id", "x", "--connect", "tcp/", "--wait", "1"]])
def test_a_malformed_endpoint_is_one_line_before_anything_starts(tmp_path, capsys, command):
    assert main([*command, *(["--run-dir", str(tmp_path / "r")] if command[0] == "train" else [])]) == 2
    assert "an endpoint is <protocol>/<address>" in error_of(capsys)
    assert not (tmp_path / "r").exists()


@pytest.mark.slow
def test_a_run_whose_output_pipe_closes_still_finishes_and_writes_everything(tmp_path):
    run_dir = tmp_path / "run"
    shell = (f"{sys.executable} -m zenrl train --algo ppo --mode inprocess --steps 30000 --eval-episodes 2 "
             f"--progress-every 0.2 --run-dir {run_dir} | head -1")
    result = subprocess.run(["bash", "-c", shell], capture_output=True, text=True, timeout=120)
    assert "Traceback" not in result.stderr and "BrokenPipeError" not in result.stderr, result.stderr
    assert_finished_cleanly(run_dir, None)


@pytest.mark.slow
def test_sighup_stops_an_inprocess_run_as_sigterm_does(tmp_path):
    run_dir = tmp_path / "run"
    training = start_training(run_dir, "--mode", "inprocess")
    try:
        wait_for_rows(run_dir)
        os.killpg(training.pid, signal.SIGHUP)  # the terminal closed
        training.communicate(timeout=60)
    finally:
        training.kill()
    assert training.returncode == 130
    assert_finished_cleanly(run_dir, "SIGHUP")


def test_a_stream_that_outlives_its_reader_still_says_whether_it_is_a_terminal():
    """The command wraps its stdout so a closed pipe cannot end a run; the wrapper must not hide a
    terminal, or progress stops being one line rewritten with \\r (and children lose ZENRL_TTY)."""
    import io
    import pty

    from zenrl.launch.streams import OutputThatOutlivesItsReader
    _, terminal = pty.openpty()
    with os.fdopen(terminal, "w") as tty:
        assert OutputThatOutlivesItsReader(tty).isatty()
    assert not OutputThatOutlivesItsReader(io.StringIO()).isatty()


# --- the learner's interpreter, started before the command's own imports (launch/spawn.py) ---------

@pytest.mark.parametrize("argv, early", [
    (["train"], True), (["train", "--algo", "dqn", "--actors", "2"], True),
    (["train", "--mode", "inprocess"], False), (["train", "--mode=inprocess"], False),
    (["train", "--help"], False), (["learner", "--listen", "tcp/127.0.0.1:7447"], False), (["watch", "x"], False),
])
def test_only_a_processes_mode_train_starts_its_learner_early(argv, early, monkeypatch):
    from zenrl.launch import spawn
    started = []
    monkeypatch.setattr(spawn, "start_interpreter", lambda warm_role="": started.append(warm_role) or "popen")
    monkeypatch.setattr(spawn, "_early", {})
    spawn.start_learner_early(argv)
    assert started == (["learner"] if early else [])


def _warm_interpreters() -> set[int]:
    found = subprocess.run(["pgrep", "-f", "zenrl.launch.child --warm"], capture_output=True, text=True).stdout
    return {int(pid) for pid in found.split()}


def _early_learners_started_by(command: subprocess.Popen, before: set[int], timeout_s: float = 20) -> set[int]:
    """The early learner interpreters that appeared since ``before``, looked for while ``command`` runs:
    once the command is gone, its early learner may end at once."""
    deadline = time.monotonic() + timeout_s
    started: set[int] = set()
    while not started and command.poll() is None and time.monotonic() < deadline:
        started = _warm_interpreters() - before
        time.sleep(0.05)
    return started


@pytest.mark.slow
def test_a_command_that_starts_no_run_leaves_no_early_learner_behind(tmp_path):
    before = _warm_interpreters()
    refused = subprocess.Popen([sys.executable, "-m", "zenrl", "train", "--gamma", "5",
                                "--run-dir", str(tmp_path / "r")],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    started = _early_learners_started_by(refused, before)
    _, err = refused.communicate(timeout=60)
    assert refused.returncode == 2 and "--gamma" in err
    assert started, "the command started no learner interpreter early, so this test shows nothing"
    assert not survivors(sorted(started), timeout_s=30), "an early learner outlived the command that refused to run"
    assert not (tmp_path / "r").exists()


@pytest.mark.slow
def test_the_learner_of_a_run_is_the_interpreter_started_early(tmp_path):
    run_dir = tmp_path / "run"
    training = start_training(run_dir)
    try:
        wait_for_rows(run_dir)
        children = subprocess.run(["pgrep", "-P", str(training.pid)], capture_output=True, text=True).stdout.split()
        commands = [Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0") for pid in children]
        # one learner, the warm one (the actors import while the learner starts, but warm for the actor role)
        assert sum(b"--warm" in command and b"learner" in command for command in commands) == 1, commands
        os.killpg(training.pid, signal.SIGINT)
        training.communicate(timeout=60)
    finally:
        training.kill()
    assert training.returncode == 130
    assert_finished_cleanly(run_dir, "SIGINT")


@pytest.mark.slow
def test_an_inprocess_run_from_a_config_file_lets_its_early_learner_go(tmp_path):
    """--mode inprocess from a --config file is not seen before the command's imports: the interpreter
    started for a learner must not idle through the whole in-process run."""
    settings = tmp_path / "settings.json"
    settings.write_text('{"mode": "inprocess"}')
    before = _warm_interpreters()
    training = start_training(tmp_path / "run", "--config", str(settings))
    try:
        started = _early_learners_started_by(training, before)
        assert started, "no learner interpreter was started early, so this test shows nothing"
        wait_for_rows(tmp_path / "run")  # the in-process run is training
        assert not survivors(sorted(started), timeout_s=20), "the early learner idles beside an in-process run"
        assert training.poll() is None
        os.killpg(training.pid, signal.SIGINT)
        training.communicate(timeout=60)
    finally:
        training.kill()
    assert training.returncode == 130


def test_overwrite_refuses_a_figures_folder_holding_a_users_files_and_touches_nothing(ppo_copy, capsys):
    assert main(["plot", str(ppo_copy)]) == 0
    capsys.readouterr()
    (ppo_copy / "figures" / "notes.txt").write_text("notes\n")
    (ppo_copy / "figures" / "mine").mkdir()
    (ppo_copy / "figures" / "mine" / "draft.png").write_bytes(b"draft")
    before, figures_before = snapshot(ppo_copy), snapshot(ppo_copy / "figures")
    assert main(["train", "--algo", "ppo", *TINY, "--seed", "1", "--run-dir", str(ppo_copy), "--overwrite"]) == 2
    err = error_of(capsys).strip()
    assert len(err.splitlines()) == 1 and "zenrl plot did not write (mine, notes.txt)" in err, err
    assert snapshot(ppo_copy) == before and snapshot(ppo_copy / "figures") == figures_before
    assert (ppo_copy / "figures" / "mine" / "draft.png").read_bytes() == b"draft"


def test_overwrite_deletes_only_the_figures_zenrl_plot_wrote(ppo_copy, capsys):
    from zenrl.algos import get_algorithm
    from zenrl.launch.rundir import FIGURE_FILES, claim_run_dir
    assert main(["plot", str(ppo_copy)]) == 0
    plotted = [Path(p).name for p in __import__("json").loads((ppo_copy / "figures" / "figures.json").read_text())]
    assert plotted and set(plotted) <= set(FIGURE_FILES)  # every figure plot writes is one --overwrite knows
    claim_run_dir(get_algorithm("ppo").config(run_dir=str(ppo_copy), seed=1), overwrite=True)
    assert not (ppo_copy / "figures").exists() and sorted(p.name for p in ppo_copy.iterdir()) == ["config.json"]
    (ppo_copy / "figures").mkdir()  # the user's own, beside the new run's config.json: refused, kept
    (ppo_copy / "figures" / "figures.json").write_text('["figures/notes.txt"]')  # a name plot never writes
    (ppo_copy / "figures" / "notes.txt").write_text("notes\n")
    with pytest.raises(TrainingError, match=r"did not write \(notes.txt\)"):
        claim_run_dir(get_algorithm("ppo").config(run_dir=str(ppo_copy), seed=2), overwrite=True)
    assert (ppo_copy / "figures" / "notes.txt").read_text() == "notes\n"


def test_a_run_already_there_is_refused_naming_only_the_files_it_holds(ppo_copy, capsys):
    for name in ("checkpoint.pt", "best.pt", "summary.json", "visited.npz"):
        (ppo_copy / name).unlink(missing_ok=True)
    assert main(["train", "--algo", "ppo", *TINY, "--run-dir", str(ppo_copy)]) == 2
    err = error_of(capsys)
    assert "holds a run already (config.json, metrics.csv): it has no checkpoint" in err, err


def test_a_folder_under_a_run_files_name_is_refused_before_overwrite_deletes_anything(ppo_copy, capsys):
    (ppo_copy / "best.pt").unlink(missing_ok=True)
    (ppo_copy / "best.pt").mkdir()
    (ppo_copy / "best.pt" / "mine.txt").write_text("mine\n")
    before = snapshot(ppo_copy)
    assert main(["train", "--algo", "ppo", *TINY, "--run-dir", str(ppo_copy), "--overwrite"]) == 2
    assert "holds other files (best.pt)" in error_of(capsys)
    assert snapshot(ppo_copy) == before and (ppo_copy / "best.pt" / "mine.txt").is_file()
