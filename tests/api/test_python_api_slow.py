"""The Python calls a notebook needs beside train and load: zenrl.evaluate, every plot drawing into the
caller's Axes and overlaying runs, zenrl.compare and zenrl.sweep, zenrl.render, figures that show in a
notebook without pyplot, and zenrl.explore redrawing in place."""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import pytest

import zenrl
from zenrl.cli.commands import main


@pytest.mark.slow
def test_sweep_returns_the_table_and_the_runs_and_shares_the_commands_report(tmp_path, capsys, monkeypatch):
    out = tmp_path / "sweep"
    table, runs = zenrl.sweep("ppo", {"clip_eps": [0.1, 0.3]}, seeds=1, out=out, steps=4096, eval_episodes=1,
                              stop_when_solved=False)
    assert list(table["setting"]) == ["ppo clip_eps=0.1", "ppo clip_eps=0.3"]
    assert [run.config["clip_eps"] for run in runs] == [0.1, 0.3]
    assert all(run.summary["env_steps"] >= 4096 and run.config["mode"] == "inprocess" for run in runs)
    assert {"table.md", "table.csv", "runs.csv", "curves_env_steps.png"} <= {p.name for p in out.iterdir()}
    capsys.readouterr()
    # the command finds the same runs in the same report: nothing is trained again
    assert main(["sweep", "--algo", "ppo", "--set", "clip-eps=0.1,0.3", "--seeds", "1", "--out", str(out)]) == 0
    assert "2 finished already, 0 to run" in capsys.readouterr().out
    # the report's curves are drawn without choosing a backend for the notebook that asked for them
    import matplotlib
    monkeypatch.setattr(matplotlib, "use", lambda *args, **kwargs: pytest.fail("selected a matplotlib backend"))
    again, _ = zenrl.sweep("ppo", {"clip_eps": [0.1, 0.3]}, seeds=1, out=out, steps=4096, eval_episodes=1,
                           stop_when_solved=False)
    assert again.equals(table)


@pytest.mark.slow
def test_render_from_python_selects_no_backend_and_imports_no_pyplot(ppo):
    script = textwrap.dedent(f"""
        import sys, matplotlib, zenrl
        zenrl.render(zenrl.load({str(ppo.run_dir)!r}), max_steps=3)
        assert matplotlib.rcParams._get_backend_or_none() is None, matplotlib.rcParams._get_backend_or_none()
        assert "matplotlib.pyplot" not in sys.modules
        print("OK")
    """)
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split()[-1] == "OK"


@pytest.mark.slow
def test_sweep_and_compare_work_from_a_script_without_a_main_guard(tmp_path):
    (tmp_path / "scripts").mkdir()
    script = tmp_path / "scripts" / "grid.py"  # no `if __name__ == "__main__":`, as a student writes it
    # a module of the working directory's that shadows one zenrl needs: the grid's runs never import it
    (tmp_path / "msgpack.py").write_text("import sys\nprint('shadowed')\nsys.exit(7)\n")
    script.write_text(
        "import zenrl\n"
        "table, runs = zenrl.sweep('ppo', {'gamma': [0.99, 0.9]}, seeds=1, steps=2048, out='sweep', eval_episodes=1)\n"
        "print(table.to_string())\n"
        "print('runs', [run.summary['env_steps'] for run in runs])\n"
        "table, runs = zenrl.compare(['ppo', 'reinforce'], seeds=1, steps=2048, out='compare', eval_episodes=1)\n"
        "print(table.to_string())\n")
    done = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=280)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "bootstrapping" not in done.stderr and "Traceback" not in done.stderr and "shadowed" not in done.stdout
    out = done.stdout
    assert "ppo gamma=0.99" in out and "ppo gamma=0.9" in out and "seeds solved" in out  # the tables, printed
    assert "reinforce" in out.split("runs [")[1]
    sweep_runs = sorted((tmp_path / "sweep" / "runs").glob("*/summary.json"))
    assert len(sweep_runs) == 2 and len(list((tmp_path / "compare" / "runs").glob("*/summary.json"))) == 2
    assert all(json.loads(path.read_text())["env_steps"] >= 2048 for path in sweep_runs)
    assert (tmp_path / "sweep" / "table.md").read_text().count("ppo gamma=") == 2


@pytest.mark.slow
def test_a_grid_run_that_fails_ends_only_its_own_process_and_the_grid_says_so(tmp_path, capsys):
    out = tmp_path / "sweep"
    (out / "runs").mkdir(parents=True)
    (out / "runs" / "ppo_gamma-0.9-seed0").write_text("not a run directory")  # that run cannot start
    with pytest.raises(zenrl.TrainingError, match=r"1 of 2 runs failed \(ppo gamma=0.9 seed 0;"):
        zenrl.sweep("ppo", {"gamma": [0.99, 0.9]}, seeds=1, out=out, steps=2048, eval_episodes=1)
    printed = capsys.readouterr().out
    assert "ppo gamma=0.9 seed 0: failed:" in printed and "is a file" in printed.split("failed:")[1].splitlines()[0]
    assert json.loads((out / "runs" / "ppo_gamma-0.99-seed0" / "summary.json").read_text())["env_steps"] >= 2048
    # the same call again trains only what is missing: the finished run is kept
    (out / "runs" / "ppo_gamma-0.9-seed0").unlink()
    table, runs = zenrl.sweep("ppo", {"gamma": [0.99, 0.9]}, seeds=1, out=out, steps=2048, eval_episodes=1)
    assert "1 finished already, 1 to run" in capsys.readouterr().out and len(table) == 2
