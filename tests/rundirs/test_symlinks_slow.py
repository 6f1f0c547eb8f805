"""A symlink planted in a run directory never makes zenrl write outside it: the lock refuses a .lock that
is not a regular file, and every other file a run or ``zenrl plot`` writes is written to a temporary file
and renamed over the link, which replaces the link and leaves what it points to as it was."""
from __future__ import annotations

import pytest

from tests.helpers import TINY_FLAGS
from tests.rundirs.test_symlinks import one_error, victim
from zenrl.cli.commands import main

FILES = ("config.json", "metrics.csv", "summary.json", "checkpoint.pt", "visited.npz", "endpoint.txt")


@pytest.mark.slow
def test_links_at_every_run_file_of_a_resumed_run_leave_their_targets_alone(ppo_copy, tmp_path):
    """Each run file a link to a file outside holding the same bytes, so the resume reads what it expects
    and goes on: it writes its own files in the run directory, and every target keeps its bytes."""
    targets = {}
    for name in FILES:
        path = ppo_copy / name
        targets[name] = victim(tmp_path / "outside", name, path.read_bytes() if path.exists() else b"tcp/x:1\n")
        path.unlink(missing_ok=True)
        path.symlink_to(targets[name])
    before = {name: target.read_bytes() for name, target in targets.items()}
    assert main(["train", "--resume", str(ppo_copy), "--steps", "8192"]) == 0
    assert {name: target.read_bytes() for name, target in targets.items()} == before
    assert not any((ppo_copy / name).is_symlink() for name in FILES if name != "endpoint.txt")
    assert sorted(p.name for p in (tmp_path / "outside").iterdir()) == sorted(f"victim-{n}" for n in FILES)


@pytest.mark.slow
def test_dangling_links_in_a_fresh_run_dir_create_nothing_outside(tmp_path):
    """Links to files that do not exist yet, endpoint.txt's too (a processes-mode run writes it)."""
    outside = tmp_path / "outside"
    outside.mkdir()
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    for name in ("metrics.csv", "checkpoint.pt", "visited.npz", "summary.json", "endpoint.txt"):
        (run_dir / name).symlink_to(outside / name)
    assert main(["train", "--algo", "ppo", *TINY_FLAGS, "--mode", "processes", "--checkpoint-every", "0.5",
                 "--run-dir", str(run_dir)]) == 0
    assert list(outside.iterdir()) == []
    assert not any(p.is_symlink() for p in run_dir.iterdir())


@pytest.mark.slow
def test_plot_writes_no_figure_through_a_link(ppo_copy, tmp_path, capsys):
    figures = ppo_copy / "figures"
    figures.mkdir()
    target = victim(tmp_path / "outside", "png")
    (figures / "learning_curve.png").symlink_to(target)
    (figures / "figures.json").symlink_to(victim(tmp_path / "outside", "json"))
    assert main(["plot", str(ppo_copy)]) == 0
    assert target.read_bytes() == b"someone else's file\n"
    assert (tmp_path / "outside" / "victim-json").read_bytes() == b"someone else's file\n"
    assert (figures / "learning_curve.png").read_bytes()[:4] == b"\x89PNG"
    capsys.readouterr()
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    for p in figures.iterdir():
        p.unlink()
    figures.rmdir()
    figures.symlink_to(elsewhere)
    assert main(["plot", str(ppo_copy)]) == 2
    assert "figures is a symbolic link" in one_error(capsys)
    assert list(elsewhere.iterdir()) == []
