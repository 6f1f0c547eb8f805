"""A run directory read from Python (``Run``: its settings, summary, metrics and visited states) and
the agent of its checkpoint (``load``, ``Agent``: act with it, and what the figures draw of it).

    run = zenrl.Run("runs/ppo-seed0-...")
    run.summary["eval_mean"], run.metrics            # summary.json, metrics.csv as a DataFrame
    agent = zenrl.load(run.run_dir)                  # or a checkpoint.pt
    action = agent.predict(obs)                      # greedy; deterministic=False samples
"""
from __future__ import annotations

import dataclasses
from functools import cached_property
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from zenrl.actors.envs import env_info
from zenrl.algos import ALGORITHMS, ConfigError, TrainConfig
from zenrl.launch.options import config_from_dict, fits_here
from zenrl.launch.resume import config_from_run_file
from zenrl.learner.best import check_best_entry, read_best
from zenrl.learner.checkpoints import load_updater, read_checkpoint
from zenrl.learner.metrics_file import read_metrics
from zenrl.learner.run_files import BEST, CHECKPOINT, VISITED, RunFileError, read_json
from zenrl.learner.visited import load_visited


class Run:
    """A run directory: its settings, its summary and its metrics, read from the files."""

    def __init__(self, run_dir: str | Path):
        self.run_dir = Path(run_dir)
        if not (self.run_dir / "config.json").is_file():
            raise FileNotFoundError(f"{self.run_dir}: no config.json there; is it a zenrl run directory?")

    @cached_property
    def config(self) -> dict:
        """Every setting of the run (config.json, with the defaults of any it leaves out), checked as
        ``zenrl train`` checks settings; RunFileError names the file and the setting that is wrong."""
        path = self.run_dir / "config.json"
        values = read_json(path)
        try:
            if values.get("algo") in ALGORITHMS:
                checked = config_from_dict(values).validate()
            else:  # a run of an algorithm no longer registered: the settings every algorithm has
                shared = {f.name for f in dataclasses.fields(TrainConfig)}
                checked = TrainConfig(**{k: v for k, v in values.items() if k in shared}).validate()
        except (ValueError, TypeError) as exc:  # ConfigError, an unknown key, a wrong type
            raise RunFileError(f"{path}: {exc}") from None
        return {**values, **checked.to_dict()}  # a setting the file leaves out: its default

    @property
    def summary(self) -> dict:
        """summary.json (solve time, greedy evaluation, counts); empty while the run has not finished."""
        path = self.run_dir / "summary.json"
        return read_json(path) if path.exists() else {}

    @property
    def metrics(self) -> pd.DataFrame:
        """metrics.csv: one row per finished episode (kind == "episode"), per update (kind == "update")
        and per --eval-every evaluation (kind == "eval"). Read afresh each time, so it follows a run that
        is still going."""
        path = self.run_dir / "metrics.csv"
        if not path.exists():
            return pd.DataFrame(columns=["kind", "env_steps", "wall_s", "episode_return"])
        return read_metrics(path)

    @property
    def visited(self) -> dict[str, np.ndarray] | None:
        """visited.npz: a uniform sample of the observations the actors sent (None before the run's end)."""
        path = self.run_dir / VISITED
        return load_visited(path, env_info(self.config["env_id"]).obs_dim) if path.exists() else None

    def agent(self) -> "Agent":
        """The policy (and critic) of the run's latest checkpoint."""
        return load(self.run_dir)

    @property
    def title(self) -> str:
        cfg = self.config
        return f"{cfg['algo']} on {cfg['env_id']}, seed {cfg['seed']}"

    def __repr__(self) -> str:
        summary = self.summary
        mean = summary.get("eval_mean")
        state = (f"eval {mean:.1f}" if summary.get("eval_episodes") and isinstance(mean, (int, float)) else
                 "finished" if summary else "not finished")
        return f"Run({str(self.run_dir)!r}: {self.title}, {state})"


class Agent:
    """A trained policy, and its critic where the algorithm has one, loaded from a checkpoint. It needs
    no other zenrl call: ``predict`` takes what a Gymnasium env returns."""

    def __init__(self, cfg: TrainConfig, policy: torch.nn.Module, critic: torch.nn.Module | None, env_steps: int):
        self.cfg, self.policy, self.critic, self.env_steps = cfg, policy, critic, env_steps
        info = env_info(cfg.env_id, cfg.env_kwargs_dict)
        self.obs_dim, self.num_actions = info.obs_dim, info.num_actions

    @property
    def algo(self) -> str:
        return self.cfg.algo

    @property
    def config(self) -> dict:
        return self.cfg.to_dict()

    @property
    def title(self) -> str:
        return f"{self.cfg.algo} on {self.cfg.env_id}, seed {self.cfg.seed}, {self.env_steps:,} env steps"

    def _batch(self, obs) -> tuple[torch.Tensor, bool]:
        array = np.asarray(obs, dtype=np.float32)
        single = array.ndim == 1
        if array.ndim not in (1, 2) or array.shape[-1] != self.obs_dim:
            raise ValueError(f"obs must have shape ({self.obs_dim},) or (n, {self.obs_dim}) for {self.cfg.env_id}, "
                             f"got {array.shape}")
        if not np.isfinite(array).all():  # a NaN would silently come out as action 0
            raise ValueError("obs holds NaN or infinite values")
        return torch.from_numpy(array.reshape(-1, self.obs_dim)), single

    @torch.no_grad()
    def predict(self, obs, deterministic: bool = True) -> int | np.ndarray:
        """The action for one observation (an int) or for a batch (an int array). Greedy by default;
        ``deterministic=False`` samples the policy (DQN: epsilon-greedy at the run's final epsilon)."""
        batch, single = self._batch(obs)
        # env_steps: where DQN's epsilon schedule stood when the checkpoint was written
        actions = self.policy.act(batch, self.env_steps, greedy=deterministic).actions.numpy()
        return int(actions[0]) if single else actions

    @torch.no_grad()
    def describe(self, obs) -> dict[str, np.ndarray]:
        """The named outputs the figures draw, for one observation or a batch: ``q`` (per action, DQN;
        QR-DQN's quantiles' mean), ``probs`` (per action, policy gradient), ``value`` (max_a Q for DQN, V
        where there is a critic), ``return_std`` (QR-DQN: the std of the greedy action's return
        distribution) and ``greedy`` (the greedy action)."""
        batch, single = self._batch(obs)
        out = {name: value.numpy() for name, value in self.policy.describe(batch).items()}
        if self.critic is not None:
            out["value"] = self.critic(batch).numpy()
        return {name: value[0] for name, value in out.items()} if single else out

    def __repr__(self) -> str:
        return f"Agent({self.title})"


def load(path: str | Path, which: str = "final") -> Agent:
    """The agent in a run directory's checkpoint.pt (``which="final"``, the policy as the run ended) or
    best.pt (``which="best"``, the policy of its best periodic evaluation, kept with ``--eval-every``),
    or in a checkpoint file. A checkpoint is trusted only as far as it is checked, before anything is
    built from it: its config as ``zenrl train`` checks one (and fitting this machine), its counters,
    and every tensor's shape, dtype and finiteness against what that config makes; RunFileError names
    the file and the first thing wrong."""
    if which not in ("final", "best"):
        raise ConfigError(f"which must be 'final' or 'best', got {which!r}")
    path = Path(path)
    name = BEST if which == "best" else CHECKPOINT
    checkpoint_path = path / name if path.is_dir() else path
    if not checkpoint_path.is_file():
        if which == "best":
            raise FileNotFoundError(f"{path}: no {BEST} there (a run keeps one only with --eval-every)")
        raise FileNotFoundError(f"{path}: no checkpoint there (expected a run directory or a {CHECKPOINT} file)")
    checkpoint = read_checkpoint(checkpoint_path)
    try:
        cfg = fits_here(config_from_dict(checkpoint["config"]))
    except (ValueError, TypeError) as exc:  # ConfigError, an unknown key or algorithm, a wrong type
        raise RunFileError(f"{checkpoint_path}: its config: {exc}") from None
    try:
        updater = load_updater(cfg, checkpoint)
    except RunFileError as exc:
        raise RunFileError(f"{checkpoint_path}: does not fit its own config ({exc})") from None
    if which == "best" and path.is_dir():  # the run's own best.pt: of the run its config.json describes
        read_best(checkpoint_path, fits_here(config_from_run_file(path / "config.json")))
    elif "best" in checkpoint:  # a best.pt given as a file: its entry at least
        check_best_entry(checkpoint_path, checkpoint, cfg)
    return Agent(cfg, updater.policy.eval(), updater.critic.eval() if updater.critic is not None else None,
                 int(checkpoint["counters"]["env_steps"]))


__all__ = ["Agent", "Run", "load"]
