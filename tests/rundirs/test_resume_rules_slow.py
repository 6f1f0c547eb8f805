"""What a resume takes and what it refuses: it checks every file before it writes any, it continues the
run only as the checkpoint's config ran it (config.json may differ only in the steps, the display
settings and where the run is), and it takes new display settings from the command line and Python."""
from __future__ import annotations

import json

import pytest

import zenrl
from zenrl.cli.commands import main


@pytest.mark.slow
def test_a_resume_with_display_settings_trains_on_from_python_and_the_command_line(ppo_copy, capsys):
    records = []
    run = zenrl.train(resume=ppo_copy, steps=8192, progress_every=0, callback=records.append)
    assert run.summary["env_steps"] >= 8192 and records
    assert json.loads((ppo_copy / "config.json").read_text())["progress_every"] == 0
    capsys.readouterr()
    assert main(["train", "--resume", str(ppo_copy), "--steps", "12288", "--progress-every", "0.5", "--json"]) == 0
    out = capsys.readouterr().out  # the progress lines the new --progress-every asks for, then the summary
    assert out.startswith("zenrl: run ") and json.loads(out[out.index("{\n"):])["env_steps"] >= 12288
    assert json.loads((ppo_copy / "config.json").read_text())["progress_every"] == 0.5
