"""A fifth algorithm is two files: the toy below is a config, an acting half and a learning half, and
once it is registered the command line, the in-process trainer, the progress line, metrics.csv,
checkpoints and zenrl.load take it like the four of the course, with no other change anywhere."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
import pytest
import torch

import zenrl
from zenrl.algos import ALGORITHMS
from zenrl.algos.adam import Adam
from zenrl.algos.algorithm import Algorithm, EnvInfo
from zenrl.algos.base import SavesParts, clip_and_step
from zenrl.algos.config import TrainConfig
from zenrl.algos.fields import option, positive
from zenrl.algos.networks import CategoricalPolicy
from zenrl.cli.commands import main
from zenrl.learner.checkpoints import seeded_updater
from zenrl.protocol import TrajectoryChunk


@dataclass
class ToyConfig(TrainConfig):
    algo: str = option("toy", "algorithm to train")
    steps: int = option(4096, "budget of environment steps", positive)
    toy_lr: float = option(1e-2, "learning rate (Adam)", positive)


class ToyUpdater(SavesParts):
    """A one-step policy gradient on each chunk: reward minus the chunk's mean reward as the advantage,
    and an entropy bonus."""

    metric_names = ("loss_policy", "loss_entropy", "toy_entropy")

    def __init__(self, cfg: ToyConfig, env: EnvInfo):
        self.cfg, self.obs_dim = cfg, env.obs_dim
        self.policy = CategoricalPolicy(cfg, env.obs_dim, env.num_actions)
        self.critic = None
        self.optimizer = Adam(self.policy.parameters(), lr=cfg.toy_lr)
        self.chunk: TrajectoryChunk | None = None
        self.weights_due = False
        self.skipped_updates = 0

    def observe(self, chunk: TrajectoryChunk, version: int) -> int:
        self.chunk = chunk
        return 0

    def ready(self, stalled: bool = False) -> bool:
        return self.chunk is not None

    @property
    def holding(self) -> int:
        return int(self.chunk is not None)

    def update(self) -> dict[str, float]:
        chunk, self.chunk = self.chunk, None
        obs = torch.tensor(chunk.observations[:-1]).reshape(-1, self.obs_dim)
        rewards = torch.tensor(chunk.rewards).reshape(-1)
        dist = self.policy.distribution(obs)
        entropy = dist.entropy().mean()
        losses = {"loss_policy": -(dist.log_prob(torch.tensor(chunk.actions).reshape(-1))
                                   * (rewards - rewards.mean())).mean(),
                  "loss_entropy": -0.01 * entropy}
        if clip_and_step(self.optimizer, sum(losses.values()), self.policy.parameters(), 1.0) is None:
            self.skipped_updates += 1
        self.weights_due = True
        return {**{k: v.item() for k, v in losses.items()}, "toy_entropy": entropy.item()}

    def parts(self) -> dict:
        return {"policy": self.policy, "optimizer": self.optimizer}


TOY = Algorithm(name="toy", config=ToyConfig, make_policy=CategoricalPolicy, make_updater=ToyUpdater,
                chunks_per_update=lambda cfg: 1, summary="toy: a one-step policy gradient, for the tests",
                headline_metrics=(("toy_entropy", "toy entropy"),))


@pytest.fixture
def toy(monkeypatch):
    monkeypatch.setitem(ALGORITHMS, "toy", TOY)
    return TOY


def test_a_registered_fifth_algorithm_trains_in_process_end_to_end(toy, tmp_path, capsys):
    run = zenrl.train(algo="toy", mode="inprocess", steps=4096, eval_episodes=2, progress_every=0.001,
                      checkpoint_every=0, run_dir=tmp_path / "run")
    summary = run.summary
    chunks = 4096 // (32 * 32)  # every chunk is one update
    assert (summary["algo"], summary["env_steps"], summary["updates"], summary["weights_version"]) == \
        ("toy", 4096, chunks, chunks)
    assert summary["eval_episodes"] == 2 and summary["skipped_updates"] == 0

    updates = run.metrics[run.metrics["kind"] == "update"]
    assert len(updates) == chunks
    assert set(ToyUpdater.metric_names) <= set(updates.columns)
    assert np.isfinite(updates[list(ToyUpdater.metric_names)].to_numpy()).all()
    assert "toy entropy 1.0" in capsys.readouterr().out  # its headline metric, near ln 3, in the progress line

    agent = zenrl.load(run.run_dir)
    assert agent.algo == "toy" and agent.critic is None
    assert agent.predict(np.zeros(6, np.float32)) in (0, 1, 2)
    initial = seeded_updater(agent.cfg, toy).policy.state_dict()
    assert any(not torch.equal(initial[k], v) for k, v in agent.policy.state_dict().items())  # it learned something


def test_the_command_line_offers_a_registered_algorithm_and_its_own_flags(toy, capsys):
    for argv, shown in ((["--help"], "toy: a one-step policy gradient"), (["train", "--algo", "toy", "--help"],
                                                                         "--toy-lr")):
        with pytest.raises(SystemExit) as exit_:
            main(argv)
        assert exit_.value.code == 0 and shown in capsys.readouterr().out
    assert main(["train", "--algo", "ppo", "--toy-lr", "0.1"]) == 2  # a toy setting is not PPO's
    assert "--toy-lr is a setting of toy, not of ppo" in capsys.readouterr().err


def test_metrics_csv_of_a_fifth_algorithm_reads_back_with_its_columns(toy, tmp_path):
    run = zenrl.train(algo="toy", mode="inprocess", steps=2048, eval_episodes=0, progress_every=0,
                      run_dir=tmp_path / "run")
    header = pd.read_csv(run.run_dir / "metrics.csv", nrows=0).columns
    assert list(header[-len(ToyUpdater.metric_names):]) == list(ToyUpdater.metric_names)


def test_a_run_of_an_algorithm_no_longer_registered_still_plots(toy, tmp_path, monkeypatch):
    run = zenrl.train(algo="toy", mode="inprocess", steps=2048, eval_episodes=0, progress_every=0,
                      run_dir=tmp_path / "run")
    monkeypatch.delitem(ALGORITHMS, "toy")
    figure = zenrl.plots.training_curves(run)
    assert {ax.get_title() for ax in figure.axes} >= set(ToyUpdater.metric_names)
