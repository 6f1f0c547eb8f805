"""bench/scaling.py and the learner counters it reads: busy fraction, chunks received."""
from __future__ import annotations

import pytest

from bench import scaling


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["reinforce", "dqn"])
def test_the_learner_capacity_is_measured_on_chunks_it_accepts(algo):
    # 8 recorded chunks are replayed under new actor ids (REINFORCE's episodes stay in order, and the
    # recording is extended when it would be replayed too often); DQN's replay fills in the warm-up.
    row = scaling.learner_capacity(algo, seconds=0.5, warmup_s=0.3, chunk_count=8)
    assert row["rejected or dropped"] == "none"
    assert row["chunks measured"] > 0 and row["chunks/s"] > 0
    assert row["env steps/s"] == pytest.approx(row["chunks/s"] * row["chunk env steps"])
    assert row["s inside handle"] >= 0.5
