"""What a person reads: the result block a run ends with, the watch line, tables, the learning curve."""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from zenrl.cli.commands import main
from zenrl.launch.grid_tables import markdown_table, summarise, text_table
from zenrl.launch.report import result_lines
from zenrl.launch.watch import live_line
from zenrl.protocol import Metrics

SUMMARY = {"algo": "ppo", "env_id": "Acrobot-v1", "seed": 3, "mode": "processes", "actors": 2, "run_dir": "runs/x",
           "solved": True, "solved_wall_s": 3.14, "solved_env_steps": 77824, "eval_mean": -81.23, "eval_std": 9.5,
           "eval_episodes": 100, "env_steps": 131072, "wall_s": 5.4, "env_steps_per_s": 24272.6, "stopped_by": None}


def test_the_result_block_says_the_solve_the_evaluation_and_where_to_look():
    lines = result_lines(SUMMARY)
    assert lines[0] == "zenrl: ppo on Acrobot-v1, seed 3: solved at 3.1 s, 77,824 env steps"
    assert "-81.2 +/- 9.5 over 100 episodes" in lines[1]
    assert "131,072 env steps in 5.4 s (24,273 steps/s), 2 actors, processes mode" in lines[2]
    text = "\n".join(lines)
    for command in ("zenrl plot runs/x", "zenrl eval runs/x", "zenrl render runs/x", "runs/x/summary.json"):
        assert command in text
    assert "stopped by" not in text and len(lines) <= 10


def test_the_commands_of_a_run_directory_with_a_space_can_be_pasted():
    text = "\n".join(result_lines({**SUMMARY, "run_dir": "runs/my run"}))
    assert "zenrl plot 'runs/my run'" in text and "zenrl eval 'runs/my run'" in text


def test_an_unsolved_stopped_run_without_evaluation_says_so_and_python_gets_no_commands():
    summary = {**SUMMARY, "solved": False, "eval_episodes": 0, "stopped_by": "SIGINT", "actors": 1}
    lines = result_lines(summary, commands=False)
    assert lines[0].endswith("seed 3: not solved") and not any("greedy evaluation" in line for line in lines)
    assert "  stopped by         SIGINT" in lines and "1 actor," in lines[1]
    assert not any("zenrl plot" in line for line in lines)


def test_train_ends_with_the_block_and_prints_the_summary_only_with_json(tmp_path, capsys):
    tiny = ["train", "--algo", "ppo", "--mode", "inprocess", "--steps", "4096", "--eval-episodes", "1",
            "--progress-every", "0"]
    assert main([*tiny, "--run-dir", str(tmp_path / "a")]) == 0
    out = capsys.readouterr().out
    assert "zenrl: ppo on Acrobot-v1, seed 0:" in out and "{" not in out
    assert main([*tiny, "--run-dir", str(tmp_path / "b"), "--json"]) == 0
    out = capsys.readouterr().out
    summary = json.loads(out[out.index("{"):])
    assert summary == json.loads((tmp_path / "b" / "summary.json").read_text())


def test_watch_lines_leave_out_counters_that_are_zero():
    quiet = live_line(Metrics("r", "actor", "0", "h", 1, 0.0, {"episodes": 3.0, "ignored_weights": 0.0,
                                                                "ignored_progress": 0.0, "renumbered": 0.0}))
    assert "episodes 3" in quiet and "ignored" not in quiet and "renumbered" not in quiet
    noisy = live_line(Metrics("r", "actor", "0", "h", 1, 0.0, {"episodes": 3.0, "ignored_weights": 2.0}))
    assert "ignored weights 2" in noisy
    learner = live_line(Metrics("r", "learner", "0", "h", 1, 0.0, {"env_steps": 5.0, "rejected": 0.0,
                                                                    "actors_silent": 0.0}))
    assert "steps 5" in learner and "rejected" not in learner and "silent" not in learner


def test_tables_print_counts_as_counts_and_other_numbers_to_one_decimal():
    runs = [{"seed": s, "solved": s < 2, "solved_wall_s": 2.0 + s, "solved_env_steps": 100_000 + s, "eval_mean": -80.0,
             "eval_std": 5.0} for s in range(3)]
    never = [{"seed": 0, "solved": False, "solved_wall_s": None, "solved_env_steps": None, "eval_mean": -300.0,
              "eval_std": 0.0}]
    table = pd.DataFrame([summarise("a", runs), summarise("b", never)], dtype=object)
    for text in (text_table(table), markdown_table(table)):
        assert "100,000" in text and "100,000.5" not in text and "100000" not in text  # median of 2 counts
        assert "-80.0" in text and "2.5" in text and "nan" not in text.lower()


@pytest.mark.parametrize("window", [5, 100])
def test_the_rolling_mean_is_bold_only_once_its_window_is_full(tmp_path, window):
    import zenrl
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    rows = [{"kind": "episode", "env_steps": 500 * (i + 1), "wall_s": float(i), "episode_return": -500.0 + i}
            for i in range(30)]
    pd.DataFrame(rows).to_csv(run_dir / "metrics.csv", index=False)
    (run_dir / "config.json").write_text(json.dumps({"algo": "ppo", "env_id": "Acrobot-v1", "seed": 0}))
    fig = zenrl.plots.learning_curve(zenrl.Run(run_dir), window=window)
    lines = {line.get_label(): line for line in fig.axes[0].get_lines()}
    bold = lines[f"rolling mean ({window} episodes)"]
    filling = lines[f"rolling mean, fewer than {window} episodes yet"]
    assert len(filling.get_xdata()) == min(window, 30)
    assert len(bold.get_xdata()) == max(30 - window + 1, 0)
    if len(bold.get_xdata()):
        # the bold line starts where the window is full: its first value is the mean of the first `window`
        assert bold.get_ydata()[0] == pytest.approx(np.mean([r["episode_return"] for r in rows[:window]]))


def test_a_setting_of_another_algorithm_is_refused_with_what_to_use_instead(tmp_path, capsys):
    assert main(["train", "--algo", "ppo", "--lr", "0.1", "--run-dir", str(tmp_path / "r")]) == 2
    assert "--lr is a setting of dqn and qrdqn, not of ppo; ppo has --actor-lr and --critic-lr" in \
        capsys.readouterr().err
    assert main(["train", "--algo", "dqn", "--actor-lr", "0.1", "--run-dir", str(tmp_path / "r")]) == 2
    assert capsys.readouterr().err.strip().endswith("not of dqn; dqn has --lr")  # not the switch --anneal-lr
    assert not (tmp_path / "r").exists()


def test_another_algorithms_config_file_says_algo_cannot_change_it(finished_runs, tmp_path, capsys):
    config = finished_runs["ppo"] / "config.json"
    assert main(["train", "--config", str(config), "--algo", "dqn", "--run-dir", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert "--config holds ppo settings, and --algo dqn has no actor_lr" in err and "drop --algo" in err
    assert not (tmp_path / "r").exists()
