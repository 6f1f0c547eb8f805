"""Returns and targets against values worked out by hand (the arithmetic is in the comments)."""
from __future__ import annotations

import math

import pytest
import torch

from zenrl.algos.returns import (
    discounted_returns,
    double_dqn_targets,
    gae,
    n_step_segments,
    n_step_targets,
    normalise,
    truncated_importance_weights,
)

F, T = False, True


def bools(*rows):
    return torch.tensor(rows, dtype=torch.bool)


def tensor(*rows):
    return torch.tensor(rows, dtype=torch.float32)


def test_gae_with_a_termination_and_a_truncation():
    # column 0 terminates after t=1; column 1 is cut by the time limit after t=1, V(final obs) = 3.
    rewards = tensor([1, -1], [1, -1], [1, -1])
    values = tensor([0.5, 0], [0.5, 0], [0.5, 0])
    next_values = tensor([0.5, 1.0], [0.5, 3.0], [2.0, 0.0])
    terminated = bools([F, F], [T, F], [F, F])
    truncated = bools([F, F], [F, T], [F, F])
    adv, ret = gae(rewards, values, next_values, terminated, truncated, gamma=0.9, lam=0.8)
    # col 0: A2 = 1 + .9*2 - .5 = 2.3; A1 = 1 - .5 = .5 (terminal: no bootstrap, trace cut);
    #        A0 = (1 + .9*.5 - .5) + .9*.8*.5 = .95 + .36 = 1.31
    # col 1: A2 = -1; A1 = -1 + .9*3 = 1.7 (bootstrap from the final obs, trace cut);
    #        A0 = (-1 + .9*1) + .72*1.7 = -.1 + 1.224 = 1.124
    torch.testing.assert_close(adv, tensor([1.31, 1.124], [0.5, 1.7], [2.3, -1.0]))
    torch.testing.assert_close(ret, adv + values)


def test_gae_lambda_one_zero_value_is_discounted_return():
    rewards = tensor([1], [1], [1])
    zeros = torch.zeros(3, 1)
    adv, _ = gae(rewards, zeros, zeros, bools([F], [F], [T]), bools([F], [F], [F]), gamma=0.5, lam=1.0)
    torch.testing.assert_close(adv, tensor([1.75], [1.5], [1.0]))


def test_discounted_returns_restart_at_episode_ends_and_bootstrap_truncations():
    rewards = tensor([1], [2], [3], [4])
    terminated = bools([F], [T], [F], [F])
    truncated = bools([F], [F], [F], [T])
    # episode 1: G1 = 2, G0 = 1 + .5*2 = 2. episode 2 cut at t=3: G3 = 4 (+ .5*10 with V), G2 = 3 + .5*G3
    plain = discounted_returns(rewards, terminated, truncated, gamma=0.5)
    torch.testing.assert_close(plain, tensor([2.0], [2.0], [5.0], [4.0]))
    values = tensor([0], [0], [0], [10])
    booted = discounted_returns(rewards, terminated, truncated, gamma=0.5, truncation_values=values)
    torch.testing.assert_close(booted, tensor([2.0], [2.0], [7.5], [9.0]))


def test_n_step_targets_stop_at_terminations_and_bootstrap_through_truncations():
    rewards = tensor([1], [1], [1], [1])
    next_values = tensor([10], [20], [30], [40])  # V(s_{t+1}); row 1 is V(final obs) of a truncation
    terminated = bools([F], [F], [T], [F])
    truncated = bools([F], [T], [F], [F])
    two = n_step_targets(rewards, next_values, terminated, truncated, gamma=0.5, n=2)
    # t0: 1 + .5*1 + .25*V(final)=20 -> 6.5 ; t1: truncated: 1 + .5*20 = 11 ; t2: terminal: 1 ;
    # t3: the segment ends after one step: 1 + .5*40 = 21
    torch.testing.assert_close(two, tensor([6.5], [11.0], [1.0], [21.0]))
    one = n_step_targets(rewards, next_values, terminated, truncated, gamma=0.5, n=1)
    torch.testing.assert_close(one, tensor([6.0], [11.0], [1.0], [21.0]))  # TD(0)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_td0_targets_are_the_one_step_segments_bit_for_bit(dtype):
    generator = torch.Generator().manual_seed(0)
    rewards, next_values = (torch.randn(8, 32, generator=generator, dtype=dtype) for _ in range(2))
    terminated, truncated = torch.rand(8, 32, generator=generator) < 0.2, torch.rand(8, 32, generator=generator) < 0.2
    seg = n_step_segments(rewards, terminated, truncated, 0.99, 1)
    general = seg.partial_return + seg.discount * (~seg.terminal).float() * next_values.gather(0, seg.last)
    assert torch.equal(n_step_targets(rewards, next_values, terminated, truncated, 0.99, 1), general)


def test_n_step_with_long_window_equals_discounted_sum_to_episode_end():
    rewards = tensor([1], [2], [3])
    next_values = tensor([0], [0], [100])
    got = n_step_targets(rewards, next_values, bools([F], [F], [T]), bools([F], [F], [F]), gamma=0.5, n=10)
    torch.testing.assert_close(got, tensor([1 + 1 + 0.75], [2 + 1.5], [3.0]))


def test_truncated_importance_weights_clip_at_one_and_are_exactly_one_on_policy():
    target = torch.log(tensor(0.5, 0.2))
    behaviour = torch.log(tensor(0.25, 0.4))
    torch.testing.assert_close(truncated_importance_weights(target, behaviour), tensor(1.0, 0.5))
    same = truncated_importance_weights(behaviour, behaviour)
    assert torch.equal(same, torch.ones(2))


def test_double_dqn_uses_online_argmax_and_target_value():
    rewards = tensor(1, 1)
    terminated = bools(F, T)  # the first is a truncation or a plain step: it bootstraps
    online = tensor([1, 5], [3, 0])
    target = tensor([10, 2], [7, 8])
    # argmax online = [1, 0] -> target values [2, 7]; 1 + .9*2 = 2.8 ; terminal -> 1
    torch.testing.assert_close(double_dqn_targets(rewards, terminated, online, target, 0.9), tensor(2.8, 1.0))
    # plain DQN is the special case online == target: max over target
    torch.testing.assert_close(double_dqn_targets(rewards, terminated, target, target, 0.9), tensor(10.0, 1.0))


def test_normalise():
    x = tensor(1, 2, 3)
    y = normalise(x)
    assert math.isclose(float(y.mean()), 0.0, abs_tol=1e-6)
    assert math.isclose(float(y.std()), 1.0, rel_tol=1e-5)
    torch.testing.assert_close(normalise(tensor(5.0)), tensor(0.0))


def test_replay_stores_n_step_transitions_cut_at_episode_and_chunk_ends():
    import numpy as np

    from tests.helpers import make_chunk
    from zenrl.algos.replay import ReplayBuffer
    chunk = make_chunk(steps=4, envs=1, truncate_at=(1, 0), terminate_at=(2, 0),
                       rewards=np.array([[1.0], [2.0], [3.0], [4.0]], np.float32))
    replay = ReplayBuffer(16, 6, gamma=0.5, n_step=2)
    replay.add_chunk(chunk)
    final_obs, obs = chunk.final_observations[0], chunk.observations[:, 0]
    np.testing.assert_allclose(replay.returns[:4], [1 + 0.5 * 2, 2, 3, 4])  # t0 runs into the truncation
    np.testing.assert_allclose(replay.discount[:4], [0.25, 0.5, 0.5, 0.5])
    np.testing.assert_array_equal(replay.terminated[:4], [False, False, True, False])
    np.testing.assert_array_equal(replay.next_obs[0], final_obs)  # bootstraps from the cut episode's last obs
    np.testing.assert_array_equal(replay.next_obs[1], final_obs)
    np.testing.assert_array_equal(replay.next_obs[3], obs[4])  # the chunk ended: a 1-step transition
    np.testing.assert_array_equal(replay.obs[:4], obs[:4])
    one_step = ReplayBuffer(16, 6, gamma=0.5, n_step=1)
    one_step.add_chunk(chunk)
    np.testing.assert_allclose(one_step.returns[:4], [1, 2, 3, 4])
    np.testing.assert_array_equal(one_step.next_obs[0], obs[1])


def test_centre_by_step_leaves_each_episode_out_of_its_own_baseline():
    from zenrl.algos.reinforce import centre_by_step
    # Episodes A, B, C: returns 1, 2, 6 at step 0; A and B reach step 1 with 4 and 2; A alone reaches step 2.
    returns = tensor(1, 4, 9, 2, 2, 6)
    steps = torch.tensor([0, 1, 2, 0, 1, 0])
    # step 0: A 1 - (2 + 6) / 2 = -3, B 2 - (1 + 6) / 2 = -1.5, C 6 - (1 + 2) / 2 = 4.5
    # step 1: A 4 - 2 = 2, B 2 - 4 = -2; step 2: A alone, no baseline to compare with -> 0
    torch.testing.assert_close(centre_by_step(returns, steps), tensor(-3, 2, 0, -1.5, -2, 4.5))
    # the plain per-step mean includes the episode's own return: (1 - 1/N) of the above, 0 where N = 1
    torch.testing.assert_close(centre_by_step(returns, steps, leave_one_out=False), tensor(-2, 1, 0, -1, -1, 3))


def test_a_batch_of_equal_returns_gives_no_policy_gradient_only_the_entropy_term():
    from zenrl.algos import get_algorithm
    from zenrl.algos.reinforce import EpisodeBatch, reinforce_loss, scaled_or_silent
    # float32 returns of 32 episodes of 500 steps all cut at the time limit: equal up to rounding noise
    generator = torch.Generator().manual_seed(0)
    returns = torch.full((500 * 32,), -99.34) + (torch.rand(500 * 32, generator=generator) - 0.5) * 9.2e-5
    assert torch.count_nonzero(scaled_or_silent(returns - returns.mean(), returns)) == 0
    # the least real difference: one episode ends a step before the limit, gamma^499 = 0.0066 on each step
    informative = returns.clone()
    informative[:500] += 0.99 ** 499
    assert scaled_or_silent(informative - informative.mean(), informative).std() == pytest.approx(1.0, rel=1e-4)

    import numpy as np

    from zenrl.algos.episodes import Episode
    cfg = get_algorithm("reinforce").config()
    policy = get_algorithm("reinforce").make_policy(cfg, 6, 3)
    rng = np.random.default_rng(0)
    episodes = [Episode(obs=rng.normal(size=(500, 6)).astype(np.float32), actions=rng.integers(0, 3, 500),
                        rewards=-np.ones(500, np.float32), behaviour_logp=np.full(500, np.log(1 / 3), np.float32),
                        policy_version=np.zeros(500, np.int64), terminated=False,
                        final_obs=np.zeros(6, np.float32)) for _ in range(4)]
    batch = EpisodeBatch(episodes)
    from zenrl.algos.returns import discounted_returns
    equal = batch.unpad(discounted_returns(batch.pad(batch.rewards), batch.pad(batch.terminated),
                                           batch.pad(batch.truncated), cfg.gamma))
    losses = reinforce_loss(policy, None, batch, equal, cfg)
    assert losses["loss_policy"].item() == 0.0 and losses["loss_entropy"].item() < 0


def test_reinforce_returns_of_a_cut_and_a_finished_episode_laid_end_to_end():
    # [r=1, r=1 (time limit cut)] then [r=1, r=1, r=1 (terminated)], gamma 0.5, no critic:
    # the cut episode's tail counts 0; the finished one sums to its end.
    rewards = tensor([1], [1], [1], [1], [1])
    terminated = bools([F], [F], [F], [F], [T])
    truncated = bools([F], [T], [F], [F], [F])
    got = discounted_returns(rewards, terminated, truncated, gamma=0.5)
    torch.testing.assert_close(got, tensor([1.5], [1.0], [1.75], [1.5], [1.0]))
    # with a critic's V(final obs) = 4 standing in for the cut tail: 1 + 0.5 * 4 = 3 at the cut
    tails = tensor([0], [4], [0], [0], [0])
    got = discounted_returns(rewards, terminated, truncated, gamma=0.5, truncation_values=tails)
    torch.testing.assert_close(got, tensor([2.5], [3.0], [1.75], [1.5], [1.0]))


def test_reinforce_returns_are_the_same_padded_per_episode_as_laid_end_to_end():
    import numpy as np

    from zenrl.algos.episodes import Episode
    from zenrl.algos.reinforce import EpisodeBatch
    rng = np.random.default_rng(0)
    episodes = []
    for length, terminated in ((5, True), (3, False), (7, True)):
        episodes.append(Episode(obs=rng.normal(size=(length, 6)).astype(np.float32),
                                actions=rng.integers(0, 3, length), rewards=rng.normal(size=length).astype(np.float32),
                                behaviour_logp=np.zeros(length, np.float32), policy_version=np.zeros(length, np.int64),
                                terminated=terminated, final_obs=np.zeros(6, np.float32)))
    batch = EpisodeBatch(episodes)
    column = discounted_returns(batch.rewards[:, None], batch.terminated[:, None], batch.truncated[:, None], 0.9)[:, 0]
    padded = batch.unpad(discounted_returns(batch.pad(batch.rewards), batch.pad(batch.terminated),
                                            batch.pad(batch.truncated), 0.9))
    torch.testing.assert_close(padded, column)
    assert batch.padded_shape == (7, 3)
