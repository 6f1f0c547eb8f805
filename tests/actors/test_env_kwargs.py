"""--env-kwargs / env_kwargs=: gymnasium.make's keyword arguments, checked, recorded in config.json,
sent to every actor in the RunConfig (where they are checked again) and used by evaluation."""
from __future__ import annotations

import inspect
import json

import gymnasium as gym
import msgpack
import numpy as np
import pytest

import zenrl
from zenrl.actors.acrobot import AcrobotVectorEnv
from zenrl.actors.envs import RECORDS, env_info, make_vector_env
from zenrl.algos.config import actor_limits
from zenrl.algos.env_kwargs import ACROBOT_IDS, ACROBOT_KEYS
from zenrl.cli.commands import main
from zenrl.launch.options import config_from_dict, config_from_settings
from zenrl.protocol import SCHEMA_VERSION, ProtocolError, decode_run_config

TINY = {"steps": 4096, "eval_episodes": 3, "progress_every": 0, "mode": "inprocess"}


@pytest.mark.parametrize("value, text", [
    ({"gravity": 3.0}, "zenrl's Acrobot-v1 takes only max_episode_steps, not gravity"),
    ({"max_episode_steps": 0}, "max_episode_steps must be an integer in [1, 1000000], got 0"),
    ({"max_episode_steps": 10**9}, "max_episode_steps must be an integer in [1, 1000000]"),
    ({"max_episode_steps": "long"}, "max_episode_steps must be an integer"),
    ({1: 2}, "every key must be a string"),
    ({"x": float("nan")}, "must be JSON-serialisable"),
    ({"x": object()}, "must be JSON-serialisable"),
    ({"x": {"nested": 1}}, "values are numbers, strings, booleans, null or lists of them"),
    ({"x": list(range(100))}, "a list of 100 items, more than 64"),
    ({f"k{i}": i for i in range(40)}, "has 40 keys, more than 32"),
    ({"render_mode": "human"}, "actors do not render"),
    ("[1, 2]", "must be a JSON object of keyword arguments"),
    ("{not json", "is not JSON"),
    ('{"x": NaN}', "is not JSON"),
    ('{"x": "' + "y" * 3000 + '"}', "characters long, more than an actor accepts (at most 2048)"),
    (5, "must be a dict (or a JSON object's text), got 5"),
])
def test_bad_env_kwargs_are_one_line_naming_the_flag_before_any_file(value, text, tmp_path, capsys):
    with pytest.raises(zenrl.ConfigError, match="--env-kwargs") as caught:
        zenrl.train("ppo", env_kwargs=value, run_dir=str(tmp_path / "api"), **TINY)
    assert text in str(caught.value) and "\n" not in str(caught.value)
    if isinstance(value, str):
        assert main(["train", "--env-kwargs", value, "--run-dir", str(tmp_path / "cli"), "--mode", "inprocess"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "--env-kwargs" in err and text in err
    assert not (tmp_path / "api").exists() and not (tmp_path / "cli").exists()


def test_kwargs_an_env_does_not_take_are_refused_in_one_line(tmp_path, capsys):
    assert main(["train", "--env-id", "CartPole-v1", "--env-kwargs", '{"gravity": 3}', "--run-dir",
                 str(tmp_path / "run"), "--mode", "inprocess"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--env-kwargs: CartPole-v1 cannot be made with" in err and "gravity" in err
    assert not (tmp_path / "run").exists()


def test_a_dict_and_its_json_text_give_the_same_config_and_an_old_config_without_the_field_loads():
    a = config_from_settings("ppo", {"env_kwargs": {"max_episode_steps": 1000}})
    b = config_from_settings("ppo", {"env_kwargs": '{"max_episode_steps": 1000}'})
    assert a.env_kwargs_dict == b.env_kwargs_dict == {"max_episode_steps": 1000}
    old = config_from_settings("ppo", {}).to_dict()
    del old["env_kwargs"]  # a config.json written before the field existed
    assert config_from_dict(old).validate().env_kwargs_dict == {}


def test_zenrls_acrobot_honours_the_time_limit_and_env_info_reports_it():
    assert env_info("Acrobot-v1", {"max_episode_steps": 20}).max_episode_steps == 20
    assert env_info("Acrobot-v1").max_episode_steps == 500
    for env in (make_vector_env("Acrobot-v1", 3, env_kwargs={"max_episode_steps": 20}),
                gym.make_vec("zenrl/Acrobot-v1", 3, vectorization_mode="vector_entry_point", max_episode_steps=20)):
        env.reset(seed=0)
        lengths = []
        for step in range(1, 41):
            _, _, terminated, truncated, _ = env.step(np.zeros(3, dtype=np.int64))
            lengths += [step] * int((terminated | truncated).sum())
        assert lengths and max(lengths) <= 40 and 20 in lengths  # cut at 20 steps, not Acrobot's usual 500
        env.close()


def test_the_acrobot_ids_and_keys_the_config_checks_are_those_of_zenrls_batched_acrobot():
    """algos/ sits below actors/ and cannot read the env records, so env_kwargs.py states which ids run the
    batched Acrobot and what it takes: they must stay what the records and the env say."""
    batched = "zenrl.actors.acrobot:AcrobotVectorEnv"
    assert {env_id for env_id, record in RECORDS.items()
            if record.vector_env is AcrobotVectorEnv or gym.spec(env_id).vector_entry_point == batched} \
        == set(ACROBOT_IDS)
    taken = set(inspect.signature(AcrobotVectorEnv).parameters) - {"num_envs", "autoreset_mode", "render_mode"}
    assert taken == set(ACROBOT_KEYS)  # render_mode: refused for every env


def run_config_payload(config: dict) -> bytes:
    return msgpack.packb({"schema": SCHEMA_VERSION, "kind": "config", "run_id": "r", "config": json.dumps(config)})


def test_an_actor_checks_the_env_kwargs_of_the_run_config_it_builds_from():
    good = config_from_settings("ppo", {"env_kwargs": {"max_episode_steps": 100}, "run_id": "r"}).to_dict()
    assert config_from_dict(decode_run_config(run_config_payload(good), "r", actor_limits()).config) \
        .validate().env_kwargs_dict == {"max_episode_steps": 100}
    with pytest.raises(ProtocolError):  # too long for an actor, before any JSON of it is parsed
        decode_run_config(run_config_payload({**good, "env_kwargs": '{"x": "' + "y" * 5000 + '"}'}), "r",
                          actor_limits())
    with pytest.raises(ProtocolError):  # an object, not the text of one: the config is flat
        decode_run_config(run_config_payload({**good, "env_kwargs": {"max_episode_steps": 100}}), "r", actor_limits())
    for bad in ('{"render_mode": "human"}', '{"max_episode_steps": 1e300}', '{"gravity": 1}', "[" * 2000):
        config = decode_run_config(run_config_payload({**good, "env_kwargs": bad}), "r", actor_limits()).config
        with pytest.raises(zenrl.ConfigError, match="--env-kwargs"):
            config_from_dict(config).validate()


def test_a_runs_checkpoint_is_checked_against_the_env_as_the_run_made_it(tmp_path):
    """Returns of -918 are impossible at Acrobot's 500-step limit and fine at 1000: a run with
    env_kwargs {"max_episode_steps": 1000} resumes, evaluates and loads its own checkpoint."""
    from tests.helpers import small_config
    from zenrl.actors.envs import env_info
    from zenrl.algos import get_algorithm
    from zenrl.learner.checkpoints import checkpoint_state
    from zenrl.learner.run_files import RunFileError
    from zenrl.learner.state_check import check_state
    from zenrl.learner.stats import RunStats

    for limit, allowed in ((1000, True), (500, False)):
        cfg = small_config(tmp_path / str(limit), "ppo", env_kwargs={"max_episode_steps": limit})
        learner = get_algorithm("ppo").make_updater(cfg, env_info(cfg.env_id, cfg.env_kwargs_dict))
        stats = RunStats(-100.0)
        stats.episodes, stats.env_steps = 1, 1000
        stats.recent_returns.append(-918.0)
        checkpoint = checkpoint_state(cfg, learner, stats)
        if allowed:
            check_state(cfg, checkpoint)
        else:
            with pytest.raises(RunFileError, match="-918"):
                check_state(cfg, checkpoint)
