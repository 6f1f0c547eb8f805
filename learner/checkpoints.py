"""A learner's checkpoint: the names of the files a run keeps it in, what it holds, and the learner
built from one.

    learner = load_learner(cfg, load_checkpoint(run_dir / CHECKPOINT))   # resume, zenrl.load
    learner = seeded_learner(cfg, algorithm)                             # a run's initial weights
    save_checkpoint(run_dir / CHECKPOINT, checkpoint_state(cfg, learner, stats))   # the learner loop
    restore(load_checkpoint(run_dir / CHECKPOINT), cfg, learner, stats, visited, run_dir)
"""
from __future__ import annotations

import time
from pathlib import Path

import torch

from zenrl.actors.envs import env_info
from zenrl.algos import Algorithm, TrainConfig, get_algorithm
from zenrl.algos.base import Learner

from .run_files import RunFileError
from .stats import RunStats
from .visited import VisitedStates, load_visited

CHECKPOINT = "checkpoint.pt"
VISITED = "visited.npz"
# The run's statistics a checkpoint keeps, under these names (RunStats attributes)
COUNTERS = ("env_steps", "updates", "episodes", "version", "dropped_chunks", "solved_wall_s", "solved_env_steps")


def seeded_learner(cfg: TrainConfig, algorithm: Algorithm) -> Learner:
    """The learner a run of ``cfg`` starts from: torch's generator seeded with the run's seed first, so
    every learner of one seed starts from the same weights."""
    torch.manual_seed(cfg.seed)
    return algorithm.make_learner(cfg, env_info(cfg.env_id))


def load_learner(cfg: TrainConfig, checkpoint: dict) -> Learner:
    """``cfg``'s learner with the learner and policy state of ``checkpoint`` (a ``load_checkpoint``
    result); RunFileError saying what does not fit."""
    learner = get_algorithm(cfg.algo).make_learner(cfg, env_info(cfg.env_id))
    try:
        learner.load_state_dict(checkpoint["learner"])
        learner.policy.load_state_dict(checkpoint["policy"])
    except (KeyError, RuntimeError, ValueError, TypeError) as exc:
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise RunFileError(reason[:200]) from None
    return learner


def checkpoint_state(cfg: TrainConfig, learner: Learner, stats: RunStats) -> dict:
    """Everything a resumed learner needs, as tensors, numbers and strings (weights_only loads it)."""
    return {"algo": cfg.algo, "config": cfg.to_dict(), "policy": learner.policy.state_dict(),
            "learner": learner.state_dict(), "wall_s": stats.wall_s,
            "counters": {name: getattr(stats, name) for name in COUNTERS},
            "recent_returns": list(stats.recent_returns), "torch_rng": torch.get_rng_state()}


def restore(checkpoint: dict, cfg: TrainConfig, learner: Learner, stats: RunStats, visited: VisitedStates,
            run_dir: Path) -> None:
    """Continue from ``checkpoint`` (a ``checkpoint_state``): the learner's state, the counters, the
    recent returns, torch's generator, the visited states kept beside it, and the wall time."""
    if checkpoint["algo"] != cfg.algo:
        raise ValueError(f"the checkpoint is of {checkpoint['algo']}, not {cfg.algo}")
    learner.load_state_dict(checkpoint["learner"])
    for name, value in checkpoint["counters"].items():
        setattr(stats, name, value)
    stats.recent_returns.extend(checkpoint["recent_returns"])
    torch.set_rng_state(checkpoint["torch_rng"])
    if (run_dir / VISITED).exists():
        visited.restore(load_visited(run_dir / VISITED))
    stats.start = time.monotonic() - checkpoint["wall_s"]  # wall time continues too
