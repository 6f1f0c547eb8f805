"""Running statistics the learner folds batch by batch: the mean and variance update they share (Chan et
al.'s parallel algorithm)."""
from __future__ import annotations

from torch import Tensor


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
