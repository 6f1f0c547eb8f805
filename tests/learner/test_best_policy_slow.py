"""The best policy of a run's periodic evaluations (--eval-every), kept as best.pt and judged again at the end."""
from __future__ import annotations

import json

import numpy as np
import pytest

import zenrl
from zenrl.learner.best import BEST


@pytest.mark.slow
def test_a_run_keeps_its_best_policy_and_reports_it_evaluated_on_the_final_episodes(tmp_path):
    run = zenrl.train(algo="ppo", mode="inprocess", steps=40_000, eval_every=8_000, eval_every_episodes=10,
                      eval_episodes=30, seed=0, run_dir=str(tmp_path / "run"), progress_every=0)
    evals = run.metrics.query("kind == 'eval'")
    best_row = evals.loc[evals["eval_mean"].idxmax()]
    best = run.summary["best"]
    assert best["env_steps"] == best_row["env_steps"] and best["selection_eval_mean"] == best_row["eval_mean"]
    agent = zenrl.load(run.run_dir, which="best")
    assert agent.env_steps == best["env_steps"]
    # the summary's best policy is judged on the final evaluation's episodes, as zenrl eval --best plays them
    returns = zenrl.evaluate(agent, episodes=30).returns
    assert best["eval_mean"] == pytest.approx(float(np.mean(returns)))
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["best"] == best
    with pytest.raises(ValueError, match="'final' or 'best'"):
        zenrl.load(run.run_dir, which="worst")
    without = zenrl.train(algo="ppo", mode="inprocess", steps=4_096, eval_episodes=2, seed=0,
                          run_dir=str(tmp_path / "plain"), progress_every=0)
    assert without.summary["best"] is None and not (tmp_path / "plain" / BEST).exists()
    with pytest.raises(FileNotFoundError, match="--eval-every"):
        zenrl.load(without.run_dir, which="best")
