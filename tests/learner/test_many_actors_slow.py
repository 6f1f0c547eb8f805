"""On-policy learning with many actors: every actor runs ahead to the end of its credit window, as
processes-mode actors do, and the data they make must still be fresh enough to learn from."""
from __future__ import annotations

import pytest

from tests.helpers import EVENT_S, small_config, until
from zenrl.actors.actor import Actor
from zenrl.algos import get_algorithm
from zenrl.learner.learner import LearnerLoop
from zenrl.protocol.session import open_session


@pytest.mark.slow
@pytest.mark.parametrize("algo, actors, settings", [
    ("ac", 4, dict(batch_steps=32)),  # one chunk per update: before, 8 chunks in flight were 8 updates
    ("ppo", 8, dict(batch_steps=128, minibatch_size=32)),  # four per update: 16 in flight were 4 updates
    ("ppo", 1, dict(batch_steps=128, minibatch_size=32)),  # one actor a whole batch ahead: lag 1, not 2
    ("ppo", 2, dict(batch_steps=128, minibatch_size=32)),
])
def test_actors_that_run_ahead_to_their_credit_window_drop_nothing_as_stale(tmp_path, algo, actors, settings):
    cfg = small_config(tmp_path, algo, actors=actors, **settings)
    algorithm = get_algorithm(algo)
    with open_session() as session:
        fleet = [Actor(cfg, algorithm, session, i, actors) for i in range(actors)]
        learner = LearnerLoop(cfg, algorithm, session, tmp_path)
        for actor in fleet:
            assert actor.wait_for_credit(timeout_s=EVENT_S), f"actor {actor.actor_id} got no weights"
        published = 0
        while learner.updates < 12:
            for actor in fleet:  # each publishes all its credit allows, with the weights it holds
                while actor.has_credit():
                    actor.run_chunk()
                    published += 1
            assert until(lambda: learner.poll(max_wait_s=0.01) == 0 and sum(learner.stats.chunks_by_actor.values()) ==
                         published, timeout_s=EVENT_S), f"the learner did not receive all {published} chunks"
            for actor in fleet:
                assert until(lambda: (actor.poll_learner(), actor.has_credit())[1], timeout_s=EVENT_S), \
                    f"actor {actor.actor_id} got no credit back after update {learner.updates}"
        assert learner.stats.dropped_chunks == 0
        assert max(learner.stats.lags) <= cfg.max_policy_lag
