"""zenrl from Python: train, evaluate, and (from ``zenrl.runs``) open a run, load its agent and act with it.

    run = zenrl.train(algo="ppo", mode="inprocess", stop_when_solved=True)
    run.summary["eval_mean"], run.metrics            # summary.json, metrics.csv as a DataFrame
    agent = zenrl.load(run.run_dir)                  # or a checkpoint.pt
    env = gymnasium.make("Acrobot-v1")
    obs, _ = env.reset(seed=0)
    action = agent.predict(obs)                      # greedy; deterministic=False samples
"""
from __future__ import annotations

from contextlib import nullcontext
from pathlib import Path
from typing import NamedTuple

import numpy as np

from zenrl.actors.envs import env_info, registered_for_children
from zenrl.actors.evaluate import evaluate_greedy
from zenrl.algos import ConfigError
from zenrl.launch.errors import TrainingError
from zenrl.launch.options import config_from_settings
from zenrl.notebook import lines_hidden, progress_bar
from zenrl.runs import Agent, Run, load


def train(algo: str = "ppo", overwrite: bool = False, resume: str | Path | None = None, callback=None,
          quiet: bool = False, **settings) -> Run:
    """Train ``algo`` with ``settings`` (the ``zenrl train`` flags with underscores: ``gamma=0.995``,
    ``hidden=(128, 128)`` or ``"128,128"``, ``mode="inprocess"``, ``tensorboard="tb"``), checked exactly as
    the command line checks them (``ConfigError`` names the setting). Prints progress as the command does
    (in a notebook: one progress bar), and returns the finished ``Run``. A ``run_dir`` that holds a run is
    refused unless ``overwrite=True``; ``resume=run_dir`` continues one (with ``steps=N``, to a larger
    budget, and the display settings of launch/resume.py's DISPLAY_SETTINGS, and a callback).
    ``quiet=True`` prints nothing but errors and warnings (``zenrl train --quiet``): no progress, no
    bar, no result. Ctrl-C (or a notebook's interrupt) stops the run with its checkpoint and summary
    written, and raises KeyboardInterrupt.

    ``callback(record)`` is called with every metrics.csv row of the learner as it is written (an
    episode's, an update's, an evaluation's) and every live metrics record of the learner and the
    actors, about once a second each (a ``MetricsRecord``: ``kind``, ``role``, ``source_id``,
    ``env_steps``, ``values``, ``timestamp``, ``host``, ``pid``), in this thread, in either mode.
    Returning False stops the run as Ctrl-C does, within one update, with its checkpoint and summary
    (``stopped_by: "callback"``), and returns the Run. An exception in it stops the run the same way,
    and is then raised again."""
    from zenrl.launch.quiet import check_quiet, quiet_output
    from zenrl.launch.report import print_result
    from zenrl.launch.resume import check_resume_settings, resume_config
    from zenrl.launch.sinks import CallbackSink
    from zenrl.launch.train import train as run_training
    if not isinstance(overwrite, bool):
        raise ConfigError(f"overwrite must be True or False, got {overwrite!r}")
    check_quiet(quiet)
    sinks = [CallbackSink(callback)] if callback is not None else []  # ConfigError unless it can be called
    if resume is not None:
        check_resume_settings(settings, flag_style=False)
        steps = config_from_settings(algo, {"steps": settings["steps"]}).steps if "steps" in settings else None
        cfg = resume_config(str(resume), steps, {k: v for k, v in settings.items() if k != "steps"})
    else:
        cfg = config_from_settings(algo, settings)
    # in a notebook: one bar instead of the progress lines and the result block
    bar = None if quiet else progress_bar(cfg)
    # The processes of a processes-mode run are fresh interpreters: an env id registered only here
    # goes to them with its registration (refused now if it cannot)
    with registered_for_children(cfg.env_id) if cfg.mode == "processes" else nullcontext(), lines_hidden(bar), \
            quiet_output(quiet):
        summary = run_training(cfg, resume=resume is not None, overwrite=overwrite,
                               sinks=(*sinks, bar) if bar is not None else tuple(sinks))
    if bar is None and not quiet:
        print_result(summary, commands=False)
    return Run(cfg.run_dir)


def evaluate_saved(path: str, episodes: int, env_id: str = "", seed: int | None = None, which: str = "final") -> dict:
    """Greedy returns of the policy in a run directory's checkpoint (or best.pt: ``load``'s ``which``),
    or in a checkpoint file."""
    if episodes < 1:
        raise ConfigError(f"--episodes must be > 0, got {episodes}")
    try:
        agent = load(path, which)
    except FileNotFoundError as exc:
        raise TrainingError(str(exc)) from None
    cfg = agent.cfg
    env_id = env_id or cfg.env_id
    target = env_info(env_id)
    if (agent.obs_dim, agent.num_actions) != (target.obs_dim, target.num_actions):
        raise ConfigError(f"--env-id {env_id} has other spaces than {cfg.env_id}, which the policy was trained on")
    returns = evaluate(agent, episodes, env_id, seed).returns
    return {"algo": cfg.algo, "env_id": env_id, "episodes": episodes, "env_steps": agent.env_steps,
            "mean": float(returns.mean()), "std": float(returns.std()), "min": float(returns.min()),
            "max": float(returns.max())}


class Evaluation(NamedTuple):
    """What ``evaluate`` measured: the mean and standard deviation of the greedy returns, and each
    episode's return."""
    mean: float
    std: float
    returns: np.ndarray


def evaluate(agent: Agent | Run | str | Path, episodes: int = 100, env_id: str | None = None,
             seed: int | None = None) -> Evaluation:
    """The greedy policy's undiscounted return over ``episodes`` episodes, each in an env of its own,
    from evaluation seeds apart from every training seed. ``agent``: an Agent, a Run, or a run directory
    or checkpoint file. ``seed`` picks the episodes (default: the run's own seed, so ``episodes`` equal to
    its ``eval_episodes`` repeats the run's final evaluation); ``env_id``: another env with the same
    spaces (default: the run's, made with the run's ``env_kwargs``)."""
    if isinstance(episodes, bool) or not isinstance(episodes, (int, np.integer)) or episodes < 1:
        raise ConfigError(f"episodes must be a whole number > 0, got {episodes!r}")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0):
        raise ConfigError(f"seed must be a whole number >= 0, got {seed!r}")
    if not isinstance(agent, Agent):
        agent = agent.agent() if isinstance(agent, Run) else load(agent)
    env_id = env_id or agent.cfg.env_id
    env_kwargs = agent.cfg.env_kwargs_dict if env_id == agent.cfg.env_id else {}  # the run's env, as it was made
    target = env_info(env_id, env_kwargs)
    if (agent.obs_dim, agent.num_actions) != (target.obs_dim, target.num_actions):
        raise ConfigError(f"env_id {env_id} has other spaces than {agent.cfg.env_id}, which the policy was "
                          "trained on")
    returns = evaluate_greedy(agent.policy, env_id, int(episodes), agent.cfg.seed if seed is None else int(seed),
                              env_kwargs)
    return Evaluation(float(returns.mean()), float(returns.std()), returns)


__all__ = ["Agent", "ConfigError", "Evaluation", "Run", "evaluate", "load", "train"]
