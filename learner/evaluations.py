"""The greedy evaluations during training (--eval-every), which judge the best policy (best.py).

    evaluations = PeriodicEvaluations(cfg, best, writes, stats.env_steps)
    if evaluations.due(stats.env_steps):
        evaluations.run(updater, stats, write_row)   # a kind=eval row; best.pt when the best so far
"""
from __future__ import annotations

from collections.abc import Callable

from zenrl.actors.evaluate import greedy_episodes
from zenrl.algos import TrainConfig
from zenrl.algos.algorithm import Updater

from .best import BestPolicy
from .checkpoints import checkpoint_state
from .run_files import BEST, FailedWrites
from .stats import RunStats


def eval_due_after(every: int, env_steps: int) -> int:
    """The env steps of the first --eval-every evaluation after ``env_steps`` (0: none)."""
    return (env_steps // every + 1) * every if every else 0


class PeriodicEvaluations:
    def __init__(self, cfg: TrainConfig, best: BestPolicy, writes: FailedWrites, env_steps: int):
        """``env_steps``: where the run is (a resumed run's checkpoint); the first evaluation is after it."""
        self.cfg, self.best, self.writes = cfg, best, writes
        self.next_at = eval_due_after(cfg.eval_every, env_steps)

    def due(self, env_steps: int) -> bool:
        return bool(self.cfg.eval_every) and env_steps >= self.next_at

    def run(self, updater: Updater, stats: RunStats, write_row: Callable[[dict], None]) -> None:
        """A greedy evaluation, logged through ``write_row`` as a kind=eval row of metrics.csv, and the
        policy kept as best.pt when it is the best so far (a write that fails is said, and the next better
        evaluation tries again). The same evaluation episodes every time, so the curve compares
        policies, not luck."""
        cfg = self.cfg
        returns = greedy_episodes(updater.policy, cfg.env_id, cfg.eval_every_episodes, cfg.seed,
                                  cfg.env_kwargs_dict, selection=True).returns
        stats.last_eval = float(returns.mean())
        write_row(stats.row("eval", {"eval_mean": stats.last_eval, "eval_std": float(returns.std())}))
        if self.best.consider(stats.last_eval, stats.env_steps, lambda: checkpoint_state(cfg, updater, stats)):
            if self.best.failed is not None:
                self.writes.failed(BEST, self.best.failed, "training goes on; the next better evaluation tries again")
            else:
                self.writes.written(BEST)
        self.next_at = eval_due_after(cfg.eval_every, stats.env_steps)
