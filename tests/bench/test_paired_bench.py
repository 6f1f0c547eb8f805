"""bench/quality.py --paired: the statistics of per-seed differences, the arms, and one tiny paired run."""
from __future__ import annotations

import json
import sys
from math import comb
from pathlib import Path

import pytest

from bench import ab, quality
from zenrl.algos import ConfigError


def bootstrap_median_cdf(n: int, j: int) -> float:
    """P(the median of n draws with replacement from 0..n-1 is <= j), n odd: at least (n + 1) / 2 of the
    draws are <= j, each with probability (j + 1) / n."""
    p = (j + 1) / n
    return sum(comb(n, k) * p**k * (1 - p) ** (n - k) for k in range((n + 1) // 2, n + 1))


def test_the_interval_of_0_to_8_is_where_the_exact_bootstrap_distribution_puts_it():
    # The resampled median is 0 with probability 0.0014 and at most 1 with 0.0304: the 2.5th percentile
    # is 1, and by symmetry the 97.5th is 7
    assert bootstrap_median_cdf(9, 0) < 0.025 < bootstrap_median_cdf(9, 1)
    assert bootstrap_median_cdf(9, 6) < 0.975 < bootstrap_median_cdf(9, 7)
    assert quality.median_difference(list(range(9))) == (9, 4.0, 1.0, 7.0)


def test_small_cases_by_hand():
    # two seeds 0, 1: resampled medians 0, 0.5, 1 with probabilities 1/4, 1/2, 1/4
    assert quality.median_difference([1.0, 0.0]) == (2, 0.5, 0.0, 1.0)
    # 0, 1, 2: a resampled median of 0 has probability 7/27 > 2.5%, so the bounds are the extremes
    assert quality.median_difference([2, 0, 1]) == (3, 1.0, 0.0, 2.0)
    # one seed: nothing to resample but itself
    assert quality.median_difference([-4.5]) == (1, -4.5, -4.5, -4.5)
    assert quality.median_difference([]) == (0, None, None, None)


def test_equal_differences_give_exactly_that_difference():
    assert quality.median_difference([-1.9] * 10) == (10, -1.9, -1.9, -1.9)


def test_the_interval_holds_the_median_and_shrinks_with_more_seeds():
    differences = [-3.0, 1.0, 2.0, 5.0, 9.0, -0.5, 4.0]
    few = quality.median_difference(differences)
    assert few.median == 2.0 and few.low <= few.median <= few.high
    many = quality.median_difference(differences * 4)
    assert many.median == 2.0 and many.low <= many.median <= many.high
    assert many.high - many.low < few.high - few.low


def test_the_bootstrap_is_the_same_on_every_call_and_refuses_what_is_not_a_number():
    differences = [0.3, -1.2, 2.5, 0.0, 1.1, -0.7]
    assert quality.median_difference(differences) == quality.median_difference(differences)
    for bad in ([1.0, float("nan")], [[1.0, 2.0]], [float("inf")]):
        with pytest.raises(ValueError):
            quality.median_difference(bad)


def test_paired_rows_count_where_b_did_better_and_compare_solve_times_where_both_solved():
    def run(eval_mean, wall=None, steps=None, timeouts=0):
        return {"eval_mean": eval_mean, "solved_wall_s": wall, "solved_env_steps": steps, "eval_timeouts": timeouts}
    a = {0: run(-80.0, 10.0, 1000), 1: run(-90.0, 20.0, 2000), 2: run(-85.0, None, None, timeouts=3),
         3: run(-70.0, 8.0, 900)}
    b = {0: run(-78.0, 12.0, 900), 1: run(-91.0, 15.0, 1500), 2: run(-70.0, 5.0, 500), 3: run(-69.0, 9.0, 800)}
    per_seed, summary = quality.paired_rows(a, b)
    assert [row["B - A greedy eval"] for row in per_seed] == [2.0, -1.0, 15.0, 1.0]
    assert per_seed[2]["B - A wall s to solve"] is None  # A did not solve seed 2
    assert per_seed[2]["A stalled"] and not per_seed[2]["B stalled"]
    by_metric = {row["metric"]: row for row in summary}
    # IQM of 4 runs: the middle two. A: -85, -80 -> -82.5; B: -78, -70 -> -74.0
    evals = by_metric["greedy eval"]
    assert (evals["A"], evals["B"], evals["B - A"]) == (-82.5, -74.0, 8.5) and evals["B better"] == "3/4"
    assert evals["95% low"] <= 8.5 <= evals["95% high"]
    # less time is better: B was slower on seeds 0 and 3, quicker on seed 1; seed 2 is left out
    wall = by_metric["wall s to solve"]
    assert wall["seeds"] == "3/4" and wall["B better"] == "1/3" and wall["B - A"] == 1.0
    assert by_metric["env steps to solve"]["B better"] == "3/3"
    stalls = by_metric["stalled runs"]
    assert stalls["A"].startswith("1/4 (") and stalls["B"].startswith("0/4 (") and stalls["B better"] == "1/4"



def test_an_arm_whose_install_does_not_count_timeouts_has_no_stall_count_not_zero():
    counted = {seed: {"eval_mean": -80.0, "solved_wall_s": 1.0, "solved_env_steps": 10, "eval_timeouts": seed % 2}
               for seed in range(4)}
    older = {seed: {"eval_mean": -80.0, "solved_wall_s": 1.0, "solved_env_steps": 10, "solved": True}
             for seed in range(4)}
    per_seed, summary = quality.paired_rows(older, counted)
    assert [row["A stalled"] for row in per_seed] == [None] * 4 and [row["B stalled"] for row in per_seed] == [
        False, True, False, True]
    stalls = {row["metric"]: row for row in summary}["stalled runs"]
    assert stalls["A"] == "not counted by this install" and stalls["B"].startswith("2/4 (")
    assert stalls["B - A"] is None and stalls["B better"] == "0/0"
    assert quality.quality_row("older", list(older.values()))["stalled runs (95%)"] == "not counted by this install"

def test_an_arm_is_settings_and_an_interpreter(tmp_path):
    arm = quality.parse_arm("B", "hidden=128,128 normalize_obs=false ent_coef=0.02", "ppo")
    assert arm.python == sys.executable
    assert arm.flags() == ["--hidden", "128,128", "--no-normalize-obs", "--ent-coef", "0.02"]
    assert quality.parse_arm("A", "", "ppo").flags() == []
    other = quality.parse_arm("A", f"{sys.executable} gamma=0.9", "dqn")
    assert other.python == sys.executable and other.flags() == ["--gamma", "0.9"]
    for text, message in (("ent_coef=0.0,0.01", "one value per setting"), ("no_such=1", "no_such"),
                          (str(tmp_path / "python"), "neither NAME=VALUE nor an executable"),
                          (f"{sys.executable} {sys.executable}", "at most one"), ("seed=3", "set by the sweep")):
        with pytest.raises(ConfigError, match=message):
            quality.parse_arm("A", text, "ppo")


def test_a_paired_output_directory_is_not_reused_for_other_arms(tmp_path):
    arms = {"ppo": [quality.parse_arm("A", "", "ppo"), quality.parse_arm("B", "ent_coef=0.02", "ppo")]}
    quality.paired_out_check(tmp_path, arms, ["--mode", "inprocess"])
    quality.paired_out_check(tmp_path, arms, ["--mode", "inprocess"])  # the same arms again: fine
    other = {"ppo": [arms["ppo"][0], quality.parse_arm("B", "ent_coef=0.03", "ppo")]}
    with pytest.raises(ConfigError, match="fresh --out"):
        quality.paired_out_check(tmp_path, other, ["--mode", "inprocess"])


def test_a_finished_run_is_reused_and_a_stopped_one_is_kept_aside_and_run_again(tmp_path, monkeypatch):
    started = []

    def fake_train(python, flags, run_dir, timeout_s):
        started.append((run_dir.name, flags))
        run_dir.mkdir()
        return {"stopped_by": None, "fresh": True}
    monkeypatch.setattr(quality, "train_summary", fake_train)
    arm = quality.parse_arm("B", "ent_coef=0.02", "ppo")
    finished, stopped, broken = tmp_path / "finished", tmp_path / "stopped", tmp_path / "broken"
    for run_dir, summary in ((finished, {"stopped_by": None}), (stopped, {"stopped_by": "SIGINT"}), (broken, None)):
        run_dir.mkdir()
        (run_dir / "metrics.csv").write_text("kept\n")
        if summary is not None:
            (run_dir / "summary.json").write_text(json.dumps(summary))
    assert quality.run_pair(arm, 3, finished, ["--mode", "inprocess"], 60.0) == {"stopped_by": None}
    assert not started
    (tmp_path / "stopped.stopped-1").mkdir()  # taken already: the next free name is used
    assert quality.run_pair(arm, 3, stopped, ["--mode", "inprocess"], 60.0)["fresh"]
    assert quality.run_pair(arm, 4, broken, ["--mode", "inprocess"], 60.0)["fresh"]
    assert (tmp_path / "stopped.stopped-2" / "metrics.csv").read_text() == "kept\n"
    assert (tmp_path / "broken.stopped-1" / "metrics.csv").read_text() == "kept\n"
    assert started == [("stopped", ["--algo", "ppo", "--seed", "3", "--mode", "inprocess", "--ent-coef", "0.02"]),
                       ("broken", ["--algo", "ppo", "--seed", "4", "--mode", "inprocess", "--ent-coef", "0.02"])]


def test_a_run_past_its_timeout_is_stopped_and_a_failed_run_is_an_error(tmp_path):
    slow, failing = tmp_path / "slow-python", tmp_path / "failing-python"
    slow.write_text("#!/bin/sh\nexec sleep 60\n")
    failing.write_text("#!/bin/sh\necho 'no module named zenrl' >&2\nexit 3\n")
    for script in (slow, failing):
        script.chmod(0o755)
    with pytest.raises(RuntimeError, match="still running after 0.5 s, stopped"):
        ab.train_summary(str(slow), ["--algo", "ppo"], tmp_path / "run", timeout_s=0.5)
    with pytest.raises(RuntimeError, match="exited 3: no module named zenrl"):
        ab.train_summary(str(failing), ["--algo", "ppo"], tmp_path / "run", timeout_s=30)


def test_a_run_starts_beside_its_run_directory_where_no_source_tree_shadows_its_install(tmp_path, monkeypatch):
    # python -m puts the cwd first on sys.path: started in a source tree, another install's zenrl train
    # would import that tree's zenrl/ folder
    (tmp_path / "zenrl").mkdir()
    python = tmp_path / "python"
    python.write_text('#!/bin/sh\nfor last; do :; done\nmkdir "$last" && pwd > "$last/cwd" && echo \'{"fresh": true}\' '
                      '> "$last/summary.json"\n')
    python.chmod(0o755)
    monkeypatch.chdir(tmp_path)
    assert ab.train_summary("./python", ["--algo", "ppo"], Path("out/runs/ppo-seed0"), timeout_s=30) == {"fresh": True}
    assert (tmp_path / "out/runs/ppo-seed0/cwd").read_text().strip() == str(tmp_path / "out/runs")
