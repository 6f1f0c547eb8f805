"""REINFORCE with several actors: how many episodes each actor gives a batch (reinforce_config.episodes_share)."""
from __future__ import annotations

import numpy as np
import pytest

from tests.helpers import ACROBOT, make_chunk, small_config
from zenrl.algos import get_algorithm
from zenrl.algos.reinforce_config import episodes_share


def test_the_share_is_whole_up_to_four_actors_and_four_actors_worth_beyond():
    assert [episodes_share(32, actors) for actors in (1, 2, 3, 4)] == [32, 32, 32, 32]
    assert [episodes_share(32, actors) for actors in (5, 8, 16, 128, 1000)] == [26, 16, 8, 1, 1]
    assert episodes_share(5, 8) == 3  # rounded up: 24 episodes, not fewer than four actors' 20
    assert episodes_share(1, 64) == 1


class Feeder:
    """Chunks in which ``n`` envs of an actor each finish one whole episode."""

    def __init__(self, learner, run_id: str):
        self.learner, self.run_id, self.seq = learner, run_id, {}

    def episodes(self, actor: int, n: int, version: int = 0) -> int:
        """Acted by weights ``version``, which are the learner's newest; returns the steps it threw away."""
        terminated = np.zeros((4, n), dtype=bool)
        terminated[-1] = True
        seq = self.seq.get(actor, 0)
        self.seq[actor] = seq + 1
        return self.learner.observe(make_chunk(steps=4, envs=n, run_id=self.run_id, actor_id=actor, seq=seq,
                                               policy_version=version, truncate_at=None, terminate_at=None,
                                               terminated=terminated, episode_steps=np.zeros(n, dtype=np.int64)),
                                    version=version)


def learner_of(tmp_path, actors: int, episodes_per_update: int):
    cfg = small_config(tmp_path, "reinforce", actors=actors, envs_per_actor=32,
                       episodes_per_update=episodes_per_update)
    learner = get_algorithm("reinforce").make_updater(cfg, ACROBOT)
    return learner, Feeder(learner, cfg.run_id)


@pytest.mark.parametrize("episodes_per_update", [32, 7])
def test_one_actor_batch_is_episodes_per_update_episodes_as_before(tmp_path, episodes_per_update):
    learner, feed = learner_of(tmp_path, 1, episodes_per_update)
    feed.episodes(0, episodes_per_update - 1)
    assert not learner.ready()
    feed.episodes(0, 1 + 5)  # one more completes the batch; five wait for the next
    assert learner.ready()
    learner.update()
    assert len(learner.episodes.complete) == 5 and not learner.ready()


@pytest.mark.parametrize("actors", [2, 4])
def test_up_to_four_actors_a_batch_waits_for_a_whole_share_of_each_as_before(tmp_path, actors):
    learner, feed = learner_of(tmp_path, actors, 32)
    for actor in range(actors):
        assert not learner.ready(), f"ready after {actor} actors' shares"
        feed.episodes(actor, 32)
    assert learner.ready()
    learner.update()
    assert not learner.episodes.complete


def test_eight_actors_give_half_a_share_each_and_the_batch_stays_four_actors_worth(tmp_path):
    """With a whole share of 32 from each of 8 actors an update waited for 256 episodes, and the default
    1M-step budget bought about a dozen updates: the run did not solve."""
    learner, feed = learner_of(tmp_path, 8, 32)
    for actor in range(8):
        assert not learner.ready(), f"ready after {actor} actors' shares"
        feed.episodes(actor, 16)
    assert learner.ready()
    learner.update()
    assert not learner.episodes.complete  # all 8 x 16 = 128 in that one update
    # an actor two shares ahead (32 episodes) does not wait for the others, as with whole shares
    feed.episodes(0, 32)
    assert learner.ready()
    learner.update()
    assert len(learner.episodes.complete) == 16
