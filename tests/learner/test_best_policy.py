"""The best policy of a run's periodic evaluations (--eval-every), kept as best.pt and judged again at the end."""
from __future__ import annotations

import pytest
import torch

import zenrl
from tests.helpers import small_config
from zenrl.actors.evaluate import greedy_episodes
from zenrl.algos import get_algorithm
from zenrl.algos.algorithm import Action
from zenrl.learner.best import BestPolicy, read_best
from zenrl.learner.checkpoints import checkpoint_state
from zenrl.learner.run_files import BEST, RunFileError
from zenrl.learner.stats import RunStats


class FirstObservations:
    """A policy that remembers the observations of its first step."""

    def __init__(self):
        self.first = None

    def act(self, obs, greedy=False):
        if self.first is None:
            self.first = obs.clone()
        return Action(torch.ones(len(obs), dtype=torch.int64), torch.zeros(len(obs)))


def test_the_selection_episodes_are_not_the_final_evaluations():
    final, selection = FirstObservations(), FirstObservations()
    greedy_episodes(final, "Acrobot-v1", 4, seed=0)
    greedy_episodes(selection, "Acrobot-v1", 4, seed=0, selection=True)
    again = FirstObservations()
    greedy_episodes(again, "Acrobot-v1", 4, seed=0, selection=True)
    assert not torch.equal(final.first, selection.first)
    assert torch.equal(selection.first, again.first)  # the same selection episodes every time


def parts(tmp_path):
    cfg = small_config(tmp_path, "ppo")
    learner = get_algorithm("ppo").make_updater(cfg, zenrl.actors.envs.env_info("Acrobot-v1"))
    stats = RunStats(-100.0)
    return cfg, learner, stats, lambda: checkpoint_state(cfg, learner, stats)


def test_best_pt_is_written_only_by_a_better_evaluation_and_keeps_that_policy(tmp_path):
    cfg, learner, stats, state = parts(tmp_path)
    best = BestPolicy(tmp_path, cfg)
    assert best.summary(lambda s: {}) is None  # no periodic evaluation: nothing to report
    stats.env_steps = 1000
    assert best.consider(-300.0, 1000, state)
    kept = {k: v.clone() for k, v in learner.policy.state_dict().items()}
    with torch.no_grad():
        for p in learner.policy.parameters():
            p.add_(1.0)  # the updates after it change the live weights
    stats.env_steps = 2000
    assert not best.consider(-350.0, 2000, state)  # worse: best.pt stays the policy at 1000
    assert best.env_steps == 1000
    for name, tensor in kept.items():
        torch.testing.assert_close(best.policy_state[name], tensor, rtol=0, atol=0)
    on_disk = read_best(tmp_path / BEST, cfg)
    assert on_disk["best"] == {"eval_mean": -300.0, "env_steps": 1000}
    # a resumed run continues from it: only a better evaluation replaces it
    again = BestPolicy(tmp_path, cfg, resume=True)
    assert (again.eval_mean, again.env_steps) == (-300.0, 1000)
    summary = again.summary(lambda policy_state: {"eval_mean": -290.0})
    assert summary == {"env_steps": 1000, "selection_eval_mean": -300.0, "eval_mean": -290.0, "file": BEST}


def test_a_best_pt_that_does_not_fit_or_says_no_evaluation_is_one_line(tmp_path):
    cfg, learner, stats, state = parts(tmp_path)
    stats.env_steps = 1000
    BestPolicy(tmp_path, cfg).consider(-300.0, 1000, state)
    checkpoint = torch.load(tmp_path / BEST, weights_only=True)
    for bad, says in (({"eval_mean": float("nan"), "env_steps": 1000}, "best entry"),
                      ({"eval_mean": -1.0, "env_steps": 10**9}, "best entry"), ("best", "best entry"),
                      ({"eval_mean": -1.0}, "best entry"),
                      ({"eval_mean": 1e300, "env_steps": 1000}, r"outside \[-500, 0\]")):  # unbeatable
        torch.save({**checkpoint, "best": bad}, tmp_path / BEST)
        with pytest.raises(RunFileError, match=says):
            BestPolicy(tmp_path, cfg, resume=True)
    torch.save(checkpoint, tmp_path / BEST)
    with pytest.raises(RunFileError, match="hidden differ"):  # another run's best.pt
        read_best(tmp_path / BEST, small_config(tmp_path / "wide", "ppo", hidden="32,32"))
    del checkpoint["best"]
    torch.save(checkpoint, tmp_path / BEST)
    with pytest.raises(RunFileError, match="best entry"):
        read_best(tmp_path / BEST, cfg)


def test_load_and_eval_of_best_check_it_against_the_run(tmp_path):
    """zenrl.load(which="best") of a run directory refuses a best.pt of another algorithm, or without its
    entry; a best.pt given as a file is checked for its entry."""
    from zenrl.learner.run_files import write_json
    cfg, learner, stats, state = parts(tmp_path)
    write_json(tmp_path / "config.json", cfg.to_dict())
    BestPolicy(tmp_path, cfg).consider(-300.0, 0, state)
    assert zenrl.load(tmp_path, which="best").env_steps == 0
    qr = small_config(tmp_path / "qr", "qrdqn")
    qr_learner = get_algorithm("qrdqn").make_updater(qr, zenrl.actors.envs.env_info("Acrobot-v1"))
    BestPolicy(tmp_path / "qr", qr).consider(-300.0, 0, lambda: checkpoint_state(qr, qr_learner, RunStats(-100.0)))
    (tmp_path / BEST).write_bytes((tmp_path / "qr" / BEST).read_bytes())  # dropped into the PPO run
    with pytest.raises(RunFileError, match="algo"):
        zenrl.load(tmp_path, which="best")
    checkpoint = torch.load(tmp_path / "qr" / BEST, weights_only=True)
    checkpoint["best"] = {"eval_mean": 7.0, "env_steps": 0}
    torch.save(checkpoint, tmp_path / "qr" / BEST)
    with pytest.raises(RunFileError, match="outside"):
        zenrl.load(tmp_path / "qr" / BEST)


def test_a_best_pt_that_cannot_be_written_costs_the_run_nothing(tmp_path):
    cfg, learner, stats, state = parts(tmp_path)
    (tmp_path / BEST).mkdir()  # not a file: the write fails
    best = BestPolicy(tmp_path, cfg)
    assert best.consider(-300.0, 0, state) and best.failed is not None
    assert best.summary(lambda s: {})["file"] is None
