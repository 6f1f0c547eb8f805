"""bench/sb3.py: the SB3 side's spec reaches its install, QR-DQN from sb3-contrib with the zoo's
settings, and an install without a module a pair needs is refused before any run."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from bench import sb3

ROOT = Path(__file__).resolve().parents[2]  # bench/ runs from here, as python -m bench.sb3
RESULT = {"solved": True, "solved_env_steps": 1, "solved_wall_s": 1.0, "env_steps": 1, "wall_s": 1.0,
          "eval_mean": -70.0, "eval_std": 1.0}


def fake_python(tmp_path: Path, imports_ok: bool = True) -> Path:
    """An executable that takes ``-c CODE [SPEC]`` like python: it keeps SPEC and prints a result line,
    and its ``import`` of anything succeeds or fails as ``imports_ok`` says."""
    script = tmp_path / "python"
    script.write_text(f"#!/bin/sh\n[ -z \"$3\" ] && exit {0 if imports_ok else 1}\n"
                      f"printf '%s' \"$3\" > {tmp_path / 'spec.json'}\necho '{json.dumps(RESULT)}'\n")
    script.chmod(0o755)
    return script


def test_qrdqns_anchor_is_sb3_contribs_qrdqn_with_the_zoos_settings(tmp_path):
    assert sb3.sb3_run(str(fake_python(tmp_path)), "qrdqn", 3, True, 60) == RESULT
    spec = json.loads((tmp_path / "spec.json").read_text())
    assert (spec["module"], spec["cls"], spec["seed"]) == ("sb3_contrib", "QRDQN", 3)
    kwargs = spec["zoo"]["kwargs"]
    assert kwargs["policy_kwargs"] == {"net_arch": [256, 256], "n_quantiles": 25}
    assert (kwargs["learning_rate"], kwargs["target_update_interval"], kwargs["exploration_final_eps"]) == \
        (6.3e-4, 250, 0.1)
    sb3.sb3_run(str(fake_python(tmp_path)), "dqn", 3, True, 60)
    assert json.loads((tmp_path / "spec.json").read_text())["module"] == "stable_baselines3"


def test_an_install_without_sb3_contrib_is_refused_before_any_run(tmp_path):
    out = tmp_path / "out"
    done = subprocess.run([sys.executable, "-m", "bench.sb3", "--sb3-python", str(fake_python(tmp_path, False)),
                           "--pairs", "dqn,qrdqn", "--out", str(out)], cwd=ROOT, capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 2 and not out.exists()
    assert "cannot import sb3_contrib, stable_baselines3, which --pairs dqn,qrdqn needs (pip install sb3-contrib " \
           "stable-baselines3 there)" in done.stderr
