"""Episode assembly across chunks, for REINFORCE."""
from __future__ import annotations

import numpy as np

from zenrl.algos.episodes import EpisodeAssembler
from tests.helpers import make_chunk


def test_episodes_span_chunks_and_end_with_the_right_final_observation():
    first = make_chunk(steps=4, envs=3, seed=1, seq=0, truncate_at=(1, 2), terminate_at=(2, 0))
    second = make_chunk(steps=4, envs=3, seed=2, seq=1, truncate_at=None, terminate_at=(0, 1), policy_version=4)
    assembler = EpisodeAssembler(max_policy_lag=8)
    assert assembler.add(first, version=4) == 0
    # env 2 was truncated at t=1 (2 steps), env 0 terminated at t=2 (3 steps)
    lengths = sorted(len(e.actions) for e in assembler.complete)
    assert lengths == [2, 3]
    truncated = next(e for e in assembler.complete if not e.terminated)
    np.testing.assert_array_equal(truncated.final_obs, first.final_observations[0])
    np.testing.assert_array_equal(truncated.rewards, first.rewards[:2, 2])
    terminal = next(e for e in assembler.complete if e.terminated)
    np.testing.assert_array_equal(terminal.final_obs, first.observations[3, 0])
    assembler.add(second, version=4)
    # env 1 ran all 4 steps of the first chunk and terminated on the first step of the second
    spanning = next(e for e in assembler.complete if len(e.actions) == 5)
    np.testing.assert_array_equal(spanning.obs, np.concatenate([first.observations[:4, 1], second.observations[:1, 1]]))
    np.testing.assert_array_equal(spanning.policy_version, [3, 3, 3, 3, 4])
    assert spanning.terminated


def test_a_missing_chunk_drops_the_unfinished_episodes_of_that_actor():
    assembler = EpisodeAssembler(max_policy_lag=8)
    assembler.add(make_chunk(steps=4, envs=3, seq=0, truncate_at=None, terminate_at=None), version=3)
    lost = assembler.add(make_chunk(steps=4, envs=3, seq=2, truncate_at=None, terminate_at=(0, 0)), version=3)
    assert lost == 12  # the 4 steps of each of the 3 envs from seq 0
    assert len(assembler.complete) == 1 and len(assembler.complete[0].actions) == 1


def test_episodes_too_stale_when_they_complete_are_dropped_and_counted():
    assembler = EpisodeAssembler(max_policy_lag=1)
    old = make_chunk(steps=4, envs=3, seq=0, truncate_at=None, terminate_at=None, policy_version=0)
    assert assembler.add(old, version=0) == 0
    # env 0 ends on the first step of a chunk acted at version 3, while the learner is at 5: its newest
    # step is 2 versions old, over the limit of 1
    lost = assembler.add(make_chunk(steps=4, envs=3, seq=1, truncate_at=None, terminate_at=(0, 0),
                                    policy_version=3), version=5)
    assert lost == 5 and assembler.complete == []


def test_a_long_episode_is_judged_by_its_newest_step_not_its_first():
    # Its first 4 steps came from version 0, its last from version 3, and the learner is at 3: a
    # 500-step time-out spans versions like this, and judged by its first step it would be dropped.
    assembler = EpisodeAssembler(max_policy_lag=1)
    assembler.add(make_chunk(steps=4, envs=3, seq=0, truncate_at=None, terminate_at=None, policy_version=0), 0)
    lost = assembler.add(make_chunk(steps=4, envs=3, seq=1, truncate_at=None, terminate_at=(0, 0),
                                    policy_version=3), version=3)
    assert lost == 0 and len(assembler.complete) == 1
    assert list(assembler.complete[0].policy_version) == [0, 0, 0, 0, 3]
