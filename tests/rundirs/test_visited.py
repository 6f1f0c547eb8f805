"""The visited-states sample is uniform over everything offered, whatever the batch sizes."""
from __future__ import annotations

import numpy as np

from zenrl.learner.visited import VisitedStates, load_visited


def test_every_observation_is_kept_with_probability_capacity_over_seen():
    stream, capacity, trials = 1000, 100, 2000
    kept = np.zeros(stream)
    batch_sizes = np.random.default_rng(1).integers(1, 80, size=100)
    for trial in range(trials):
        visited = VisitedStates(capacity, 1, seed=trial)
        start = 0
        for size in batch_sizes:
            size = min(size, stream - start)
            visited.add(np.arange(start, start + size, dtype=np.float32)[:, None], env_steps=start)
            start += size
            if start == stream:
                break
        assert visited.size == capacity and len(set(visited.sample[:, 0].tolist())) == capacity
        kept[visited.sample[:, 0].astype(int)] += 1
    expected = trials * capacity / stream  # 200 for every position
    assert abs(kept[:100].mean() - expected) < 6 and abs(kept[-100:].mean() - expected) < 6  # early = late
    assert np.abs(kept - expected).max() < 5 * np.sqrt(expected)  # no position far off


def test_sample_round_trips_through_the_run_directory(tmp_path):
    visited = VisitedStates(50, 6)
    visited.add(np.ones((30, 6), np.float32), env_steps=30)
    visited.save(tmp_path / "visited.npz")
    data = load_visited(tmp_path / "visited.npz")
    assert data["observations"].shape == (30, 6) and int(data["seen"]) == 30 and (data["env_steps"] == 30).all()
