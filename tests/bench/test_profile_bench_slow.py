"""bench/profile.py run for real: a profiled PPO run whose tables add up."""
from __future__ import annotations

import json
import sys

import pandas as pd
import pytest

from bench import profile


@pytest.mark.slow
def test_the_bench_profiles_a_ppo_run_whose_rows_add_up_to_its_wall(tmp_path, monkeypatch):
    monkeypatch.setattr(sys, "argv", ["profile", "--algos", "ppo", "--seeds", "1", "--out", str(tmp_path),
                                      "--bare-steps", "50"])
    profile.main()
    table = pd.read_csv(tmp_path / "profile.csv")
    wait = table[(table["seed"] == "0") & (table["table"] == "wait")].set_index("part")["seconds"]
    chain = wait[[part for part, _, _ in profile.CHAIN]]  # every moment recorded
    assert chain.notna().all() and chain.sum() == pytest.approx(wait.iloc[0], rel=1e-6)
    learner = [f"· learner: {profile.LABELS[name]}" for name in profile.LEARNER_SPANS]
    assert wait[learner].sum() <= 1.02 * wait[profile.TRAINING]  # the spans fit in their window
    assert wait["· learner: waiting for chunks, and outside any span"] >= -0.02 * wait[profile.TRAINING]
    per_update = table[(table["seed"] == "0") & (table["table"] == "per update")].set_index("part")
    parts = per_update.loc[[profile.LABELS[name] for name in profile.LEARNER_SPANS], "seconds"]
    assert parts.sum() == pytest.approx(per_update.loc[profile.PER_UPDATE, "seconds"])
    assert per_update.loc[profile.BARE, "seconds"] > 0 and per_update.loc[profile.BARE, "count"] == 16
    assert "where the wait goes" in (tmp_path / "profile.md").read_text()
    names = {json.loads(path.read_text())["name"] for path in (tmp_path / "spans" / "ppo-seed0").iterdir()}
    assert {"command", "learner-0", "actor-0", "bench"} <= names
