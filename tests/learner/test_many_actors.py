"""On-policy learning with many actors: every actor runs ahead to the end of its credit window, as
processes-mode actors do, and the data they make must still be fresh enough to learn from."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from tests.helpers import ACROBOT, EVENT_S, FakeClock, make_chunk, small_config, until
from zenrl.actors.actor import Actor
from zenrl.algos import get_algorithm
from zenrl.algos.ppo import PPOUpdater, ppo_loss
from zenrl.algos.rollout import stack_chunks
from zenrl.learner.learner import LearnerLoop
from zenrl.protocol.credit import credit_window
from zenrl.protocol.session import open_session


@pytest.mark.parametrize("algo, actors, chunks_per_update", [("ac", 4, 4), ("ac", 3, 3), ("ppo", 8, 8),
                                                             ("ppo", 3, 6), ("ppo", 2, 4)])
def test_an_on_policy_batch_takes_an_equal_share_from_every_actor(tmp_path, algo, actors, chunks_per_update):
    # 32-step chunks; ac's batch is one chunk and ppo's four, as in their defaults
    settings = {"ac": dict(batch_steps=32), "ppo": dict(batch_steps=128, minibatch_size=32)}[algo]
    cfg = small_config(tmp_path, algo, actors=actors, **settings)
    assert get_algorithm(algo).chunks_per_update(cfg) == chunks_per_update


def test_a_batch_holds_each_chunk_in_its_own_columns_with_its_final_observations_and_its_lag():
    chunks = [make_chunk(steps=4, envs=3, seed=seed, truncate_at=(1, seed)) for seed in range(3)]
    rollout = stack_chunks(chunks, [0, 1, 2])
    for lag, chunk in enumerate(chunks):
        columns = slice(3 * lag, 3 * lag + 3)
        np.testing.assert_array_equal(rollout.obs[:, columns], chunk.observations[:-1])
        np.testing.assert_array_equal(rollout.next_obs[:, columns], chunk.next_observations())
        np.testing.assert_array_equal(rollout.next_obs[1, columns][chunk.truncated[1]], chunk.final_observations)
        assert (rollout.policy_lag[:, columns] == lag).all()


@pytest.mark.parametrize("actors, lead_chunks, window", [(1, -1, 8), (2, -1, 4), (4, -1, 2), (8, -1, 2),
                                                         (1, 0, 4), (1, 3, 7), (8, 0, 1)])
def test_by_default_an_actor_may_run_one_share_of_an_update_ahead(tmp_path, actors, lead_chunks, window):
    # PPO's batch of 128 steps is four 32-step chunks, rounded up to a chunk per actor
    cfg = small_config(tmp_path, "ppo", actors=actors, batch_steps=128, minibatch_size=32, lead_chunks=lead_chunks)
    assert credit_window(get_algorithm("ppo").chunks_per_update(cfg), actors, cfg.lead_chunks) == window


@pytest.mark.parametrize("actors, envs, window", [(1, 64, 8), (2, 64, 2), (3, 64, 2), (4, 64, 2), (8, 64, 2),
                                                 (1, 128, 4), (1, 256, 2), (1, 1024, 2), (1, 4, 8)])
def test_a_lone_reinforce_actors_share_is_8192_env_steps_in_1_to_4_chunks_and_several_actors_get_one(tmp_path, actors,
                                                                                                       envs, window):
    # The defaults' 64 x 32-step chunks: one actor may publish 4 chunks beyond its share of 4 (with a window of
    # 2 it waited through every update); smaller chunks get no more than 4, larger ones at least 1; several
    # actors, one each
    cfg = small_config(tmp_path, "reinforce", actors=actors, envs_per_actor=envs, chunk_steps=32)
    assert credit_window(get_algorithm("reinforce").chunks_per_update(cfg), actors, cfg.lead_chunks) == window


def test_ppo_clips_against_the_learners_own_policy_and_weighs_the_lag_by_the_ratio_to_the_acting_policy(tmp_path):
    """Decoupled PPO: data acted by older weights starts an update unclipped (the ratio is to the
    learner's policy at the update's start), and its advantage is weighted by pi_prox / mu."""
    cfg = small_config(tmp_path, "ppo", batch_steps=32, minibatch_size=32)
    learner = PPOUpdater(cfg, ACROBOT)
    chunk = make_chunk(steps=8, envs=4, run_id=cfg.run_id)
    rollout = stack_chunks([chunk], [2])
    with torch.no_grad():
        proximal = learner.policy.distribution(rollout.obs).log_prob(rollout.actions)
    # the acting policy gave half the actions twice the probability the learner gives them, half half of it
    shift = torch.where(torch.arange(proximal.numel()).reshape(proximal.shape) % 2 == 0, math.log(2), -math.log(2))
    rollout = rollout._replace(behaviour_logp=proximal + shift)
    batch = learner._flatten_with_advantages(rollout)
    expected = torch.where(shift.reshape(-1) > 0, 0.5, 2.0)  # pi/mu: 1/2 where mu = 2 pi, 2 where mu = pi/2
    assert torch.allclose(batch.lag_weights, expected, atol=1e-5)
    losses = ppo_loss(learner.policy, learner.critic, batch, cfg)
    assert losses["clip_fraction"] == 0 and abs(float(losses["approx_kl"])) < 1e-6  # against mu, every ratio clipped
    assert math.isclose(float(losses["lag_weight"]), 1.25, rel_tol=1e-5)


def test_a_reinforce_update_waits_for_an_equal_share_of_episodes_from_every_actor(tmp_path):
    """With 4 actors of 32 envs, 128 episodes run at once: an update of only the first 32 to end left
    the others aging through several updates (a mean lag of 3.2 versions, and a policy that fell apart
    after solving). It takes --episodes-per-update from each actor."""
    cfg = small_config(tmp_path, "reinforce", actors=4, envs_per_actor=32, episodes_per_update=32)
    learner = get_algorithm("reinforce").make_updater(cfg, ACROBOT)
    terminated = np.zeros((4, 32), dtype=bool)
    terminated[-1] = True  # every env's episode starts with the chunk and ends at its last step
    for actor in range(4):
        assert not learner.ready(), f"ready after {32 * actor} episodes"
        learner.observe(make_chunk(steps=4, envs=32, run_id=cfg.run_id, actor_id=actor, seq=0, policy_version=0,
                                   truncate_at=None, terminate_at=None, terminated=terminated,
                                   episode_steps=np.zeros(32, dtype=np.int64)), version=0)
    assert learner.ready()
    learner.update()
    assert not learner.ready() and not learner.episodes.complete  # all 128 went into that one update


def test_a_learner_with_fewer_live_actors_than_configured_updates_without_waiting_for_the_stall_timeout(
        tmp_path):
    """A batch takes a share from each of --actors; with one of four alive it cannot fill. Once that
    actor has its whole window unconsumed nothing more can come, so the learner updates on what it has
    at once (it used to wait STALL_S, 2 s, for each update: 250 env steps/s)."""
    cfg = small_config(tmp_path, "ac", actors=4, batch_steps=32)
    algorithm = get_algorithm("ac")
    with open_session() as session:
        actor = Actor(cfg, algorithm, session, 0, 4)
        # On a clock that never moves no STALL_S passes (and poll waits for nothing): only the window rule
        # can trigger the update
        learner = LearnerLoop(cfg, algorithm, session, tmp_path, clock=FakeClock())
        assert actor.wait_for_credit(timeout_s=EVENT_S) and until(lambda: learner.roster.actors_alive == {"0"})
        for update in range(1, 4):
            while actor.has_credit():
                actor.run_chunk()
            assert until(lambda: (learner.poll(), learner.updates)[1] >= update, timeout_s=EVENT_S), \
                f"update {update} did not come (updates {learner.updates}, window {learner.credit.window})"
            assert until(lambda: (actor.poll_learner(), actor.has_credit())[1], timeout_s=EVENT_S)
        assert learner.stats.dropped_chunks == 0
