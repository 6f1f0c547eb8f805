"""--env-kwargs / env_kwargs=: gymnasium.make's keyword arguments, checked, recorded in config.json,
sent to every actor in the RunConfig (where they are checked again) and used by evaluation."""
from __future__ import annotations

import json

import gymnasium as gym
import pandas as pd
import pytest

import zenrl
from tests.actors.test_env_kwargs import TINY


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["inprocess", "processes"])
def test_a_time_limit_reaches_every_actor_the_learner_and_the_evaluation(mode, tmp_path):
    run = zenrl.train("ppo", **{**TINY, "mode": mode}, env_kwargs={"max_episode_steps": 50},
                      run_dir=str(tmp_path / "r"))
    assert json.loads((tmp_path / "r" / "config.json").read_text())["env_kwargs"] == '{"max_episode_steps": 50}'
    episodes = run.metrics[run.metrics["kind"] == "episode"]
    assert len(episodes) >= 32 and episodes["episode_length"].max() == 50  # Acrobot's own limit is 500
    assert run.summary["eval_mean"] >= -50 and sum(run.summary["rejected"].values()) == 0
    assert zenrl.evaluate(run, episodes=3).returns.min() >= -50  # evaluated in the run's env, as it was made
    resumed = zenrl.train(resume=run.run_dir, steps=8192)
    assert resumed.metrics[resumed.metrics["kind"] == "episode"]["episode_length"].max() == 50


@pytest.mark.slow
def test_an_envs_own_parameters_reach_its_actors(tmp_path):
    """CartPole's sutton_barto_reward gives 0 a step and -1 at the fall, instead of 1 a step."""
    run = zenrl.train("ppo", **TINY, env_id="CartPole-v1", env_kwargs={"sutton_barto_reward": True},
                      run_dir=str(tmp_path / "r"))
    returns = pd.to_numeric(run.metrics[run.metrics["kind"] == "episode"]["episode_return"])
    assert len(returns) > 10 and returns.max() <= 0 and returns.min() >= -1


@pytest.mark.slow
def test_a_wrapper_trains_as_docs_python_md_says_through_a_registered_id(tmp_path, monkeypatch):
    (tmp_path / "mywrappers.py").write_text(
        "import gymnasium as gym\n\n"
        "def shaped_acrobot(**kwargs):\n"
        "    return gym.wrappers.TransformReward(gym.make('Acrobot-v1', **kwargs), lambda r: r / 10)\n\n"
        "gym.register('MyShapedAcrobot-v0', entry_point='mywrappers:shaped_acrobot', max_episode_steps=500,\n"
        "             reward_threshold=-10.0)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    import mywrappers  # noqa: F401  (registers the id)
    try:
        run = zenrl.train("ppo", **TINY, env_id="MyShapedAcrobot-v0", env_kwargs={"max_episode_steps": 30},
                          run_dir=str(tmp_path / "r"))
    finally:
        gym.registry.pop("MyShapedAcrobot-v0", None)
    episodes = run.metrics[run.metrics["kind"] == "episode"]
    assert episodes["episode_length"].max() == 30
    returns, lengths = pd.to_numeric(episodes["episode_return"]), episodes["episode_length"]
    # the wrapper's reward: -0.1 a step (and 0 on a step that reaches the goal), not Acrobot's -1
    assert ((returns >= -lengths / 10 - 1e-6) & (returns <= -(lengths - 1) / 10 + 1e-6)).all()
