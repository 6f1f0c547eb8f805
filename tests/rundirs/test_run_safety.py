"""A user's run is never lost: refusals before any file is touched, signals that never interrupt the
final save, run files others can read, and one-line errors that name the file or flag."""
from __future__ import annotations

import os
import shutil
import stat
from pathlib import Path

import pytest

from tests.helpers import TINY_FLAGS as TINY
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
