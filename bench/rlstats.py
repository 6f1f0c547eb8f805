"""The statistics that bench/quality.py reports, after Agarwal et al. 2021, "Deep Reinforcement Learning at
the Edge of the Statistical Precipice" (the ``rliable`` package): the interquartile mean (IQM) of runs'
scores with a stratified bootstrap interval, the same for paired differences, and a binomial interval for
the rate of runs that fail in some way.

    iqm([-80.1, -75.2, ...])                                  # the mean of the middle half of the runs
    interval([-80.1, -75.2, ...], iqm)                        # Estimate(value, low, high), 95%
    paired_interval(a_scores, b_scores, iqm)                  # IQM(B) - IQM(A), seeds resampled as pairs
    wilson(2, 20)                                             # Estimate(0.1, 0.028, 0.301)

Every score here is one run's (one seed's) result on one task, Acrobot-v1, so the stratified bootstrap
(runs resampled with replacement within each task) resamples the runs. The interval is the percentile
interval of the resamples' statistic, rliable's default. Resamples draw from a fixed RNG seed, so a report
is the same each time it is made from the same runs.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from statistics import NormalDist
from typing import NamedTuple

import numpy as np

RESAMPLES = 10_000
BOOTSTRAP_SEED = 0


class Estimate(NamedTuple):
    value: float | None  # None without any score
    low: float | None
    high: float | None

    def text(self, digits: int = 1) -> str:
        """'-76.2 (-78.0 to -74.9)', or 'n/a'."""
        if self.value is None:
            return "n/a"
        return f"{self.value:.{digits}f} ({self.low:.{digits}f} to {self.high:.{digits}f})"


def iqm(scores) -> float:
    """The interquartile mean: the mean of the scores left once the lowest and highest quarter (rounded
    down, as scipy.stats.trim_mean(scores, 0.25) cuts) are set aside. Over the last axis."""
    x = np.sort(np.asarray(scores, dtype=float), axis=-1)
    cut = int(0.25 * x.shape[-1])
    return np.mean(x[..., cut:x.shape[-1] - cut], axis=-1)


def median(scores) -> float:
    return np.median(np.asarray(scores, dtype=float), axis=-1)


def _checked(scores) -> np.ndarray:
    x = np.asarray(scores, dtype=float)
    if x.ndim != 1 or not np.isfinite(x).all():
        raise ValueError(f"scores must be a list of finite numbers, got {scores!r}")
    return x


def _percentiles(resampled: np.ndarray, level: float) -> tuple[float, float]:
    low, high = np.percentile(resampled, [50 * (1 - level), 50 * (1 + level)])
    return float(low), float(high)


def interval(scores: Sequence[float], statistic: Callable = iqm, level: float = 0.95, resamples: int = RESAMPLES,
             seed: int = BOOTSTRAP_SEED) -> Estimate:
    """``statistic`` of the runs' ``scores`` and its bootstrap ``level`` interval (runs resampled with
    replacement ``resamples`` times)."""
    x = _checked(scores)
    if len(x) == 0:
        return Estimate(None, None, None)
    index = np.random.default_rng(seed).integers(0, len(x), size=(resamples, len(x)))
    return Estimate(float(statistic(x)), *_percentiles(statistic(x[index]), level))


def paired_interval(a: Sequence[float], b: Sequence[float], statistic: Callable = iqm, level: float = 0.95,
                    resamples: int = RESAMPLES, seed: int = BOOTSTRAP_SEED) -> Estimate:
    """statistic(b) - statistic(a), with ``a[i]`` and ``b[i]`` the two arms' runs of one seed, and its
    bootstrap interval: the seeds are resampled, each keeping its pair, so what both arms share on a
    seed (its initial weights; in lockstep in-process mode the whole run but for the change) cancels."""
    x, y = _checked(a), _checked(b)
    if len(x) != len(y):
        raise ValueError(f"paired scores must be as many in both arms, got {len(x)} and {len(y)}")
    if len(x) == 0:
        return Estimate(None, None, None)
    index = np.random.default_rng(seed).integers(0, len(x), size=(resamples, len(x)))
    return Estimate(float(statistic(y) - statistic(x)), *_percentiles(statistic(y[index]) - statistic(x[index]), level))


def wilson(successes: int, trials: int, level: float = 0.95) -> Estimate:
    """The rate ``successes`` / ``trials`` and its Wilson score interval (which, unlike the normal
    approximation, stays inside [0, 1] and is not empty at 0 of n)."""
    if not 0 <= successes <= trials:
        raise ValueError(f"need 0 <= successes <= trials, got {successes} of {trials}")
    if trials == 0:
        return Estimate(None, None, None)
    z = NormalDist().inv_cdf(0.5 + level / 2)
    p = successes / trials
    centre = (p + z * z / (2 * trials)) / (1 + z * z / trials)
    half = z / (1 + z * z / trials) * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials))
    return Estimate(p, max(0.0, centre - half), min(1.0, centre + half))
