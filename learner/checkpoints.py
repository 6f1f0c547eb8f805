"""A learner's checkpoint: the names of the files a run keeps it in, and the learner built from one.

    learner = load_learner(cfg, load_checkpoint(run_dir / CHECKPOINT))   # resume, zenrl.load
    learner = seeded_learner(cfg, algorithm)                             # a run's initial weights
"""
from __future__ import annotations

import torch

from zenrl.actors.envs import env_info
from zenrl.algos import Algorithm, TrainConfig, get_algorithm
from zenrl.algos.base import Learner

from .run_files import RunFileError

CHECKPOINT = "checkpoint.pt"
VISITED = "visited.npz"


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
