"""The best policy of a run, as its periodic greedy evaluations (--eval-every) judge it: kept as best.pt.

    best = BestPolicy(run_dir, resume)               # a resumed run continues from its best.pt
    best.consider(eval_mean, env_steps, state)       # after each periodic evaluation; writes best.pt if better
    best.summary(evaluate)                           # at the end: the best policy evaluated again, fresh

best.pt is a checkpoint of the moment of the best evaluation (``checkpoint_state``), with a ``best`` entry
saying that evaluation's mean and its env steps, so ``zenrl.load`` and ``zenrl eval`` read it as they read
checkpoint.pt. The periodic evaluations play episodes of their own seeds (``greedy_episodes``'
``selection``), apart from the final evaluation's: choosing on the same episodes that then report would
favour the policy that was luckiest on them.
"""
from __future__ import annotations

import copy
import math
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from zenrl.actors.envs import env_info, return_bounds
from zenrl.actors.evaluate import greedy_episodes

from .checkpoints import read_checkpoint, save_checkpoint
from .run_files import BEST, RunFileError
from .state_check import check_state
from .stats import evaluation_fields

if TYPE_CHECKING:
    from zenrl.algos import TrainConfig


class BestPolicy:
    def __init__(self, run_dir: Path, cfg: TrainConfig, resume: bool = False):
        """A resumed run's best.pt, if it has one, is checked as a checkpoint is (``read_best``) and
        continued from: a later evaluation replaces it only by beating it."""
        self.path = Path(run_dir) / BEST
        self.eval_mean = -math.inf  # of the best periodic evaluation so far
        self.env_steps: int | None = None
        self.policy_state: dict | None = None  # the best policy's weights, for the final evaluation
        self.failed: OSError | None = None  # the last write that failed, if the newest best is not on disk
        if resume and self.path.exists():
            checkpoint = read_best(self.path, cfg)
            self.eval_mean, self.env_steps = checkpoint["best"]["eval_mean"], checkpoint["best"]["env_steps"]
            self.policy_state = checkpoint["policy"]

    def consider(self, eval_mean: float, env_steps: int, state: Callable[[], dict]) -> bool:
        """Keep the policy of ``state()`` (a ``checkpoint_state``) as best.pt if ``eval_mean`` beats every
        earlier evaluation. A write that fails is kept in ``failed`` (the run goes on, and the next better
        evaluation tries again); True when this one is the new best."""
        if not eval_mean > self.eval_mean:
            return False
        checkpoint = state()
        # a state dict holds the live tensors, which the next updates change: the best one's are copies
        policy_state = {name: tensor.clone() for name, tensor in checkpoint["policy"].items()}
        self.eval_mean, self.env_steps, self.policy_state = eval_mean, env_steps, policy_state
        try:
            save_checkpoint(self.path, {**checkpoint, "best": {"eval_mean": eval_mean, "env_steps": env_steps}})
            self.failed = None
        except OSError as exc:
            self.failed = exc
        return True

    def summary(self, evaluate: Callable[[dict], dict]) -> dict | None:
        """summary.json's ``best``: when and how well it was chosen, and ``evaluate(its policy state)``
        (the final evaluation's fresh episodes, so both policies are judged on the same ones); None
        without any periodic evaluation."""
        if self.policy_state is None:
            return None
        return {"env_steps": self.env_steps, "selection_eval_mean": self.eval_mean, **evaluate(self.policy_state),
                "file": BEST if self.failed is None else None}


def final_evaluation(policy, cfg: TrainConfig) -> Callable[[dict], dict]:
    """``BestPolicy.summary``'s judge: a policy shaped as ``policy`` (a copy, with the weights given)
    plays the final evaluation's fresh episodes, as summary.json's own evaluation fields report them."""
    def evaluate(policy_state: dict) -> dict:
        judged = copy.deepcopy(policy)
        judged.load_state_dict(policy_state)
        return evaluation_fields(greedy_episodes(judged, cfg.env_id, cfg.eval_episodes, cfg.seed,
                                                 cfg.env_kwargs_dict))
    return evaluate


def read_best(path: Path, cfg: TrainConfig) -> dict:
    """best.pt of ``cfg``'s run: checked as a checkpoint of that run is (``read_checkpoint``,
    ``check_state``: the same algorithm, shapes and counters), its config that of the run, and its
    ``best`` entry (``check_best_entry``); RunFileError naming the file."""
    checkpoint = read_checkpoint(path)
    mine, theirs = cfg.to_dict(), checkpoint["config"]
    differ = sorted(k for k in ("algo", "env_id", "env_kwargs", "hidden") if theirs.get(k) != mine.get(k))
    if differ:
        raise RunFileError(f"{path}: is not this run's ({', '.join(differ)} differ from its config)")
    try:
        check_state(cfg, checkpoint)
    except RunFileError as exc:
        raise RunFileError(f"{path}: does not fit the run's config ({exc})") from None
    check_best_entry(path, checkpoint, cfg)
    return checkpoint


def check_best_entry(path: Path, checkpoint: dict, cfg: TrainConfig) -> None:
    """RunFileError unless ``checkpoint`` has a ``best`` entry a run writes: the mean of a greedy
    evaluation inside the returns ``cfg``'s env gives (``return_bounds``), taken at env steps the
    checkpoint has seen."""
    best = checkpoint.get("best")
    mean, steps = (best.get("eval_mean"), best.get("env_steps")) if isinstance(best, dict) else (None, None)
    if not (isinstance(mean, float) and math.isfinite(mean) and isinstance(steps, int) and not isinstance(steps, bool)
            and 0 <= steps <= checkpoint["counters"].get("env_steps", -1)):
        raise RunFileError(f"{path}: its best entry is not an evaluation's mean and the env steps it was taken at")
    bounds = return_bounds(env_info(cfg.env_id, cfg.env_kwargs_dict))
    if bounds is not None and not bounds[0] - 1e-3 <= mean <= bounds[1] + 1e-3:
        raise RunFileError(f"{path}: its best evaluation {mean:g} lies outside [{bounds[0]:g}, {bounds[1]:g}], the "
                           f"returns {cfg.env_id} gives")
