"""Running statistics the learner folds batch by batch: the mean and variance update they share (Chan et
al.'s parallel algorithm), and the discounted return's running spread that ``--value-norm returns`` scales
rewards by (``ReturnScale``, SB3's VecNormalize(norm_reward=True))."""
from __future__ import annotations

import numpy as np
import torch
from torch import Tensor, nn

from zenrl.protocol import TrajectoryChunk


def folded_moments(mean: Tensor, var: Tensor, total: float, batch: Tensor) -> tuple[Tensor, Tensor, float]:
    """The mean, (biased) variance and count of what (``mean``, ``var``, ``total``) summarise together
    with the rows of ``batch`` (n, ...): Chan et al.'s parallel update, exact whatever the batches."""
    n = float(len(batch))
    batch_mean, batch_var = batch.mean(0), batch.var(0, unbiased=False)
    delta = batch_mean - mean
    new_total = total + n
    new_mean = mean + delta * (n / new_total)
    new_var = (var * total + batch_var * n + delta.pow(2) * (total * n / new_total)) / new_total
    return new_mean, new_var, new_total


class ReturnScale(nn.Module):
    """A running estimate of the discounted return's standard deviation, as SB3's VecNormalize keeps
    it: each (actor, env) stream keeps a running return G <- gamma x G + r, set back to 0 after an
    episode's end, and every step's G is folded into a running mean and variance (SB3's
    RunningMeanStd, with its prior of PRIOR_COUNT of a sample at variance 1). The learner learns each
    reward as r / ``scale()``, clipped to +-CLIP (SB3's clip_reward), ``scale()`` = sqrt(var + EPSILON).

    The learner sees a stream's rewards in order in its chunks, as each arrives (``observe``): a chunk's
    G are folded at once, which gives the statistics SB3's step-by-step folds give, the update being
    exact. A stream whose chunks do not follow on (a chunk lost, the actor restarted) and an episode
    that starts in the chunk start G at 0.

    The statistics are buffers: they travel with the critic's state, so checkpoints and resume carry
    them. The running returns do not (SB3 does not pickle its either): a resumed learner starts every
    stream at 0."""

    CLIP = 10.0
    EPSILON = 1e-8
    PRIOR_COUNT = 1e-4

    def __init__(self, gamma: float):
        super().__init__()
        self.gamma = gamma
        self.register_buffer("mean", torch.zeros((), dtype=torch.float64))
        self.register_buffer("var", torch.ones((), dtype=torch.float64))
        self.register_buffer("count", torch.full((), self.PRIOR_COUNT, dtype=torch.float64))
        self.running: dict[int, np.ndarray] = {}  # actor -> each env's G after the actor's last chunk
        self.next_seq: dict[int, int] = {}  # actor -> the seq of the chunk that follows on

    def observe(self, chunk: TrajectoryChunk) -> None:
        """Run each of the chunk's streams' G through its steps, and fold every step's G into the statistics."""
        steps, envs = chunk.rewards.shape
        actor = chunk.actor_id
        running = self.running.get(actor)
        if running is None or running.shape != (envs,) or self.next_seq.get(actor) != chunk.seq:
            running = np.zeros(envs)
        self.next_seq[actor] = chunk.seq + 1
        running = np.where(chunk.episode_steps == 0, 0.0, running)
        ends = chunk.terminated | chunk.truncated
        returns = np.empty((steps, envs))
        for t in range(steps):
            running = self.gamma * running + chunk.rewards[t]
            returns[t] = running
            running = np.where(ends[t], 0.0, running)
        self.running[actor] = running
        self.fold(torch.as_tensor(returns.reshape(-1)))

    @torch.no_grad()
    def fold(self, returns: Tensor) -> None:
        """Fold the running returns ``returns`` (float64) into the statistics; a fold that would leave a
        scale float32 cannot hold (rewards near float32's largest) is left out."""
        mean, var, total = folded_moments(self.mean, self.var, float(self.count), returns)
        if not (torch.isfinite(mean.float()) and torch.isfinite((var + self.EPSILON).sqrt().float())):
            return
        self.mean.copy_(mean)
        self.var.copy_(var)
        self.count.fill_(total)

    def scale(self) -> Tensor:
        """sqrt(var + EPSILON), in float32: the discounted return one unit of the learnt rewards stands for."""
        return (self.var + self.EPSILON).sqrt().float()

    def clip(self, rewards: Tensor) -> Tensor:
        """``rewards`` clipped to +-CLIP scales: r / scale clipped to +-CLIP, in discounted return."""
        bound = self.CLIP * self.scale()
        return rewards.clamp(-bound, bound)
