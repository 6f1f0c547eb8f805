"""Episode assembly across chunks, for REINFORCE."""
from __future__ import annotations

import numpy as np

from tests.helpers import make_chunk
from zenrl.algos.episodes import EpisodeAssembler


def test_episodes_span_chunks_and_end_with_the_right_final_observation():
    first = make_chunk(steps=4, envs=3, seed=1, seq=0, truncate_at=(1, 2), terminate_at=(2, 0),
                       episode_steps=np.zeros(3, np.int64))  # an actor's first chunk: every episode starts
    # after it, env 0 has taken 1 step of a new episode, env 1 all 4 of its first, env 2 2 of a new one
    second = make_chunk(steps=4, envs=3, seed=2, seq=1, truncate_at=None, terminate_at=(0, 1), policy_version=4,
                        episode_steps=np.array([1, 4, 2]))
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
    assembler.add(make_chunk(steps=4, envs=3, seq=0, truncate_at=None, terminate_at=None,
                             episode_steps=np.zeros(3, np.int64)), version=3)
    # seq 1 never came: the 4 steps each env took in seq 0 are dropped, and so is every piece of seq 2
    # up to its episode's end (env 0's first step, the others' 4), whose beginnings went with seq 1
    lost = assembler.add(make_chunk(steps=4, envs=3, seq=2, truncate_at=None, terminate_at=(0, 0),
                                    episode_steps=np.array([8, 8, 8])), version=3)
    assert lost == 12 + 1 + 8 and assembler.complete == []
    # the stream goes on from there: env 0's next episode (3 steps so far) ends in seq 3 and is kept
    assembler.add(make_chunk(steps=4, envs=3, seq=3, truncate_at=None, terminate_at=(1, 0),
                             episode_steps=np.array([3, 12, 12])), version=3)
    assert [len(e.actions) for e in assembler.complete] == [5]


def test_a_restarted_actors_episodes_are_not_spliced_onto_its_predecessors():
    """The successor numbers its chunks on from its predecessor, so no seq is missing; its first chunk
    starts every episode at 0, which is how the assembler tells that the episodes it holds are dead."""
    assembler = EpisodeAssembler(max_policy_lag=8)
    assembler.add(make_chunk(steps=4, envs=3, seq=0, truncate_at=None, terminate_at=None,
                             episode_steps=np.zeros(3, np.int64)), version=0)
    lost = assembler.add(make_chunk(steps=4, envs=3, seq=1, truncate_at=None, terminate_at=(2, 0),
                                    episode_steps=np.zeros(3, np.int64)), version=0)
    assert lost == 12  # the predecessor's open episodes
    assert [len(e.actions) for e in assembler.complete] == [3]  # the successor's own, from its start


def test_a_piece_of_an_episode_whose_start_was_never_seen_is_not_an_episode():
    """A learner resumed under a running actor first sees it mid-episode."""
    assembler = EpisodeAssembler(max_policy_lag=8)
    lost = assembler.add(make_chunk(steps=4, envs=3, seq=40, truncate_at=None, terminate_at=(1, 0),
                                    episode_steps=np.array([120, 7, 0])), version=9)
    assert lost == 2 + 4  # env 0 up to its end; env 1's whole piece; env 2 starts here and is kept open
    assert assembler.complete == [] and sorted(k[1] for k in assembler.open) == [0, 2]


def test_episodes_too_stale_when_they_complete_are_dropped_and_counted():
    assembler = EpisodeAssembler(max_policy_lag=1)
    old = make_chunk(steps=4, envs=3, seq=0, truncate_at=None, terminate_at=None, policy_version=0,
                     episode_steps=np.zeros(3, np.int64))
    assert assembler.add(old, version=0) == 0
    # env 0 ends on the first step of a chunk acted at version 3, while the learner is at 5: its newest
    # step is 2 versions old, over the limit of 1
    lost = assembler.add(make_chunk(steps=4, envs=3, seq=1, truncate_at=None, terminate_at=(0, 0),
                                    policy_version=3, episode_steps=np.full(3, 4)), version=5)
    assert lost == 5 and assembler.complete == []


def test_a_long_episode_is_judged_by_its_newest_step_not_its_first():
    # Its first 4 steps came from version 0, its last from version 3, and the learner is at 3: a
    # 500-step time-out spans versions like this, and judged by its first step it would be dropped.
    assembler = EpisodeAssembler(max_policy_lag=1)
    assembler.add(make_chunk(steps=4, envs=3, seq=0, truncate_at=None, terminate_at=None, policy_version=0,
                             episode_steps=np.zeros(3, np.int64)), 0)
    lost = assembler.add(make_chunk(steps=4, envs=3, seq=1, truncate_at=None, terminate_at=(0, 0),
                                    policy_version=3, episode_steps=np.full(3, 4)), version=3)
    assert lost == 0 and len(assembler.complete) == 1
    assert list(assembler.complete[0].policy_version) == [0, 0, 0, 0, 3]
