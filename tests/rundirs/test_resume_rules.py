"""What a resume takes and what it refuses: it checks every file before it writes any, it continues the
run only as the checkpoint's config ran it (config.json may differ only in the steps, the display
settings and where the run is), and it takes new display settings from the command line and Python."""
from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

import zenrl
from zenrl.algos import ConfigError
from zenrl.cli.commands import main
from zenrl.launch.errors import TrainingError
from zenrl.launch.resume import DISPLAY_SETTINGS, check_resume_settings, resume_config


def snapshot(run_dir: Path) -> dict[str, bytes]:
    return {str(p.relative_to(run_dir)): p.read_bytes() for p in sorted(run_dir.rglob("*")) if p.is_file()}


def edit_config(directory: Path, **changes) -> None:
    path = directory / "config.json"
    path.write_text(json.dumps({**json.loads(path.read_text()), **changes}, indent=2))


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("zenrl: error: ") and "Traceback" not in err, err
    return err


def test_a_metrics_row_whose_env_steps_has_5000_digits_is_refused_before_any_file_is_written(ppo_copy, capsys):
    path = ppo_copy / "metrics.csv"
    lines = path.read_text().splitlines()
    fields = lines[1].split(",")
    fields[2] = "9" * 5000
    path.write_text("\n".join([lines[0], ",".join(fields), *lines[2:]]) + "\n")
    before = snapshot(ppo_copy)
    assert main(["train", "--resume", str(ppo_copy), "--steps", "8192"]) == 2
    err = one_error_line(capsys)
    assert f"{path}, line 2: env_steps is '99999999999999999999', 5000 characters long" in err, err
    assert snapshot(ppo_copy) == before


def test_hand_edits_to_config_json_are_refused_naming_the_settings(ppo_copy, capsys):
    edit_config(ppo_copy, gamma=0.5, actors=3, eval_episodes=7)
    before = snapshot(ppo_copy)
    assert main(["train", "--resume", str(ppo_copy), "--steps", "8192"]) == 2
    err = one_error_line(capsys)
    assert "config.json differs from the run's checkpoint.pt in actors (3; the checkpoint's 1), gamma (0.5; the " \
           "checkpoint's 0.99), eval_episodes (7; the checkpoint's 1): a resume continues the run as it ran" in err, err
    with pytest.raises(TrainingError, match=r"differs from the run's checkpoint.pt in actors"):
        zenrl.train(resume=ppo_copy, steps=8192)
    assert snapshot(ppo_copy) == before


def test_config_json_may_differ_in_the_steps_the_display_settings_and_where_the_run_is(ppo_copy, tmp_path):
    edit_config(ppo_copy, steps=123, progress_every=5.0, tensorboard=str(tmp_path / "tb"), run_dir="/elsewhere",
                run_id="moved-run", listen="tcp/127.0.0.1:7999", zenoh_config="")
    before = snapshot(ppo_copy)
    cfg = resume_config(str(ppo_copy), 8192)
    assert (cfg.steps, cfg.progress_every, cfg.run_dir, cfg.run_id) == (8192, 5.0, str(ppo_copy), "moved-run")
    assert snapshot(ppo_copy) == before


@pytest.mark.parametrize("in_checkpoint, in_config, taken", [(True, False, True), (False, True, False)])
def test_a_solved_run_told_to_train_on_may_not_have_checkpointed_since(ppo_copy, in_checkpoint, in_config, taken):
    """A resume of a solved run to a larger budget turns stop_when_solved off in config.json: until its
    next checkpoint the checkpoint still says on. The other way round is a hand edit."""
    path = ppo_copy / "checkpoint.pt"
    checkpoint = torch.load(path, weights_only=True)
    checkpoint["counters"].update(episodes=150, solved_env_steps=2048, solved_wall_s=0.01)
    checkpoint["config"]["stop_when_solved"] = in_checkpoint
    torch.save(checkpoint, path)
    edit_config(ppo_copy, stop_when_solved=in_config)
    if taken:
        assert resume_config(str(ppo_copy), 8192).stop_when_solved is False
    else:
        with pytest.raises(TrainingError, match=r"in stop_when_solved \(True; the checkpoint's False\)"):
            resume_config(str(ppo_copy), 8192)


def test_a_resume_takes_the_display_settings_and_refuses_the_others():
    check_resume_settings(["steps", *DISPLAY_SETTINGS], flag_style=False)
    check_resume_settings(["--resume", "--steps", "--progress-every", "--tensorboard", "--json"], flag_style=True)
    with pytest.raises(ConfigError, match=r"progress_every, tensorboard change only what it shows\); drop gamma"):
        check_resume_settings(["steps", "gamma", "progress_every"], flag_style=False)
    with pytest.raises(ConfigError, match=r"--progress-every, --tensorboard change only what it shows\); drop "
                                          r"--actors"):
        check_resume_settings(["--resume", "--actors", "--progress-every"], flag_style=True)


def test_display_settings_given_to_a_resume_are_checked_as_train_checks_them(ppo_copy):
    before = snapshot(ppo_copy)
    assert resume_config(str(ppo_copy), 8192, {"progress_every": 0}).progress_every == 0.0
    with pytest.raises(ConfigError, match=r"--progress-every must be a number, got 'often'"):
        resume_config(str(ppo_copy), 8192, {"progress_every": "often"})
    assert snapshot(ppo_copy) == before
