"""bench/rlstats.py: the IQM, its bootstrap intervals and the Wilson interval, against hand-computed answers."""
from __future__ import annotations

import numpy as np
import pytest

from bench import rlstats


def test_the_iqm_is_the_mean_of_the_middle_half_as_scipys_trim_mean_cuts():
    # 8 scores: the lowest 2 and highest 2 go, the mean of 3, 4, 5, 6 is 4.5
    assert rlstats.iqm([8, 1, 7, 2, 6, 3, 5, 4]) == 4.5
    # 10 scores: int(2.5) = 2 from each end; an outlier on either side moves nothing
    assert rlstats.iqm([-500, 1, 2, 3, 4, 5, 6, 7, 8, 1e9]) == np.mean([2, 3, 4, 5, 6, 7])
    # 3 scores: int(0.75) = 0, nothing is cut
    assert rlstats.iqm([1, 2, 9]) == 4.0
    # along the last axis, as the bootstrap calls it
    assert list(rlstats.iqm(np.array([[1, 2, 3, 4], [10, 20, 30, 40]]))) == [2.5, 25.0]


def test_an_interval_holds_its_statistic_and_is_a_point_for_equal_scores():
    assert rlstats.interval([-80.0] * 20) == (-80.0, -80.0, -80.0)
    scores = [-90.0, -85.0, -84.0, -80.0, -79.0, -78.0, -76.0, -75.0, -74.0, -60.0]
    estimate = rlstats.interval(scores)
    assert estimate.value == rlstats.iqm(scores) and estimate.low < estimate.value < estimate.high
    assert estimate == rlstats.interval(scores)  # the same resamples every time
    assert rlstats.interval([]) == (None, None, None) and rlstats.interval([]).text() == "n/a"
    with pytest.raises(ValueError):
        rlstats.interval([1.0, float("nan")])


def test_the_median_interval_of_two_scores_is_where_the_exact_bootstrap_puts_it():
    # resampled medians of {0, 1}: 0, 0.5, 1 with probabilities 1/4, 1/2, 1/4
    assert rlstats.interval([1.0, 0.0], rlstats.median) == (0.5, 0.0, 1.0)


def test_a_paired_interval_cancels_what_both_arms_share_on_a_seed():
    # seeds spread from -120 to -60, B better by exactly 2 on every seed: the difference is 2, no wider
    a = list(np.linspace(-120, -60, 20))
    b = [x + 2 for x in a]
    assert rlstats.paired_interval(a, b) == pytest.approx((2.0, 2.0, 2.0))
    # unpaired, the same arms' intervals overlap widely
    assert rlstats.interval(b).low < rlstats.interval(a).high
    with pytest.raises(ValueError, match="as many"):
        rlstats.paired_interval([1.0, 2.0], [1.0])


def test_the_wilson_interval_by_hand():
    # 2 of 20, z = 1.95996: centre (0.1 + z^2/40) / (1 + z^2/20) = 0.16437, half-width 0.13654
    estimate = rlstats.wilson(2, 20)
    assert estimate.value == 0.1
    assert estimate.low == pytest.approx(0.02787, abs=1e-4) and estimate.high == pytest.approx(0.30103, abs=1e-4)
    # none of 20 is not "exactly 0": the interval reaches up to z^2 / (20 + z^2) = 0.1611
    none = rlstats.wilson(0, 20)
    assert none.value == 0.0 and none.low == 0.0 and none.high == pytest.approx(0.1611, abs=1e-4)
    assert rlstats.wilson(0, 0) == (None, None, None)
    with pytest.raises(ValueError):
        rlstats.wilson(3, 2)
