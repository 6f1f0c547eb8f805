"""What the learners estimate from: REINFORCE's batches (silent ones, shares per actor), PPO's lag weight,
DQN's n-step targets across chunks."""
from __future__ import annotations

import copy
import math

import numpy as np
import pytest
import torch

from tests.helpers import ACROBOT, RUN, make_chunk
from zenrl.algos import get_algorithm
from zenrl.algos.nstep import NStepStreams
from zenrl.algos.ppo import PPOMinibatch, PPOUpdater, ppo_loss
from zenrl.algos.rollout import stack_chunks
from zenrl.protocol import TrajectoryChunk

# --- REINFORCE -------------------------------------------------------------------------------------------


def episodes_chunk(actor: int, seq: int, rewards: np.ndarray, ends: str = "terminated", ending=None,
                   episode_steps=None, version: int = 0, seed: int = 0) -> TrajectoryChunk:
    """A chunk of len(rewards) steps in which each env's episode started with the chunk (or
    ``episode_steps`` before) and the envs of ``ending`` (all by default) end it at the last step."""
    steps, envs = rewards.shape
    ending = np.arange(envs) if ending is None else np.asarray(ending)
    done = np.zeros((steps, envs), dtype=bool)
    done[-1, ending] = True
    rng = np.random.default_rng(seed)
    return make_chunk(steps=steps, envs=envs, run_id=RUN, actor_id=actor, seq=seq, policy_version=version,
                      truncate_at=None, terminate_at=None, rewards=rewards.astype(np.float32),
                      terminated=done if ends == "terminated" else np.zeros_like(done),
                      truncated=done if ends == "truncated" else np.zeros_like(done),
                      final_observations=rng.uniform(-1, 1, (int(done.sum()) if ends == "truncated" else 0, 6))
                      .astype(np.float32),
                      observations=rng.uniform(-1, 1, (steps + 1, envs, 6)).astype(np.float32),
                      episode_steps=np.zeros(envs, np.int64) if episode_steps is None else np.asarray(episode_steps),
                      episode_returns=np.zeros(0, np.float32), episode_lengths=np.zeros(0, np.int64))


def reinforce_learner(**settings):
    cfg = get_algorithm("reinforce").config(run_id=RUN, envs_per_actor=4, episodes_per_update=4, **settings)
    return get_algorithm("reinforce").make_updater(cfg.validate(), ACROBOT)


def assert_same_bits(a, b, where="state"):
    """Equal bit for bit: every tensor of the same dtype and the same values, every other value equal."""
    if isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for key in a:
            assert_same_bits(a[key], b[key], f"{where}[{key!r}]")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same_bits(x, y, f"{where}[{i}]")
    elif isinstance(a, torch.Tensor):
        assert a.dtype == b.dtype and torch.equal(a, b), where
    else:
        assert a == b, where


def test_a_batch_of_time_outs_leaves_the_policy_and_adams_state_exactly_as_they_were():
    learner = reinforce_learner()
    rng = np.random.default_rng(1)
    for update in range(3):  # informative batches: the episodes' rewards differ, and Adam gathers momentum
        learner.observe(episodes_chunk(0, update, rng.normal(size=(12, 4)), version=update, seed=update), update)
        assert learner.ready()
        metrics = learner.update()
        assert learner.weights_due and "loss_policy" in metrics
    assert learner.skipped_updates == 0 and learner.optimizer.state_dict()["state"]
    parameters = copy.deepcopy(dict(learner.policy.named_parameters()))
    optimizer = copy.deepcopy(learner.optimizer.state_dict())
    seen = int(learner.policy.normalizer.count)
    # four time-outs of equal rewards: no action did better than another
    learner.observe(episodes_chunk(0, 3, -np.ones((12, 4)), ends="truncated", version=3, seed=3), 3)
    assert learner.ready()
    metrics = learner.update()
    assert_same_bits(dict(learner.policy.named_parameters()), parameters, "parameters")
    assert_same_bits(learner.optimizer.state_dict(), optimizer, "optimizer")
    assert learner.skipped_updates == 1 and metrics["silent_batches"] == 1 and "loss_policy" not in metrics
    # its observations are folded into the normaliser's statistics, which the weights carry to the actors
    assert int(learner.policy.normalizer.count) == seen + 4 * 12 and learner.weights_due and not learner.ready()
    # the next informative batch steps again
    learner.observe(episodes_chunk(0, 4, rng.normal(size=(12, 4)), version=3, seed=4), 3)
    assert "loss_policy" in learner.update() and learner.weights_due and learner.skipped_updates == 1


def test_a_learned_baseline_makes_no_batch_silent():
    """With --baseline value the critic learns from every batch, time-outs included."""
    learner = reinforce_learner(baseline="value")
    learner.observe(episodes_chunk(0, 0, -np.ones((12, 4)), ends="truncated"), 0)
    before = copy.deepcopy(learner.critic.state_dict())
    metrics = learner.update()
    assert learner.weights_due and learner.skipped_updates == 0 and "loss_value" in metrics
    assert not all(torch.equal(before[k], v) for k, v in learner.critic.state_dict().items())


def test_a_reinforce_batch_takes_a_share_from_each_actor_not_the_first_episodes_to_end():
    learner = reinforce_learner(actors=2)
    rewards = lambda steps: np.random.default_rng(steps).normal(size=(steps, 4))  # noqa: E731
    # actor 0 ends 4 episodes of 3 steps, then 2 of 5; actor 1 ends 2 of 3 and keeps 2 open
    learner.observe(episodes_chunk(0, 0, rewards(3)), 0)
    learner.observe(episodes_chunk(0, 1, rewards(5), ending=[0, 1]), 0)
    learner.observe(episodes_chunk(1, 0, rewards(3), ending=[0, 1]), 0)
    # 8 episodes, two shares' worth, but only one actor has its share
    assert not learner.ready() and learner.episodes.complete_by_actor() == {0: 6, 1: 2}
    learner.observe(episodes_chunk(1, 1, rewards(4), episode_steps=[0, 0, 3, 3]), 0)
    assert learner.ready()
    learner.update()
    # 4 of each went in, each actor's oldest first: actor 0's two 5-step episodes wait for the next batch
    assert learner.episodes.complete_by_actor() == {0: 2, 1: 2} and not learner.ready()
    assert [len(e.actions) for e in learner.episodes.complete if e.actor == 0] == [5, 5]


def test_a_reinforce_batch_does_not_wait_for_a_gone_actor_beyond_a_second_share():
    learner = reinforce_learner(actors=2)
    rewards = np.random.default_rng(0).normal(size=(3, 4))
    learner.observe(episodes_chunk(0, 0, rewards), 0)  # actor 1 never delivers
    assert not learner.ready()
    assert learner.ready(stalled=True)  # no data for a while: the shares there are
    learner.observe(episodes_chunk(0, 1, rewards), 0)
    assert learner.ready()  # actor 0 has finished a second share
    learner.update()
    assert learner.episodes.complete_by_actor() == {0: 4} and not learner.ready()  # one share per actor per batch


# --- PPO -------------------------------------------------------------------------------------------------


def test_ppo_weighs_the_lag_by_pi_prox_over_mu_not_truncated_at_one():
    cfg = get_algorithm("ppo").config(run_id=RUN, batch_steps=4, minibatch_size=4, norm_adv=False).validate()
    learner = PPOUpdater(cfg, ACROBOT)
    with torch.no_grad():  # a uniform proximal policy: pi_prox(a|s) = 1/3 for every action
        learner.policy.logits_net[-1].weight.zero_()
        learner.policy.logits_net[-1].bias.zero_()
    mu = np.array([[1 / 6, 2 / 3], [1 / 3, 1 / 3000]])  # the acting policy's probabilities of the actions taken
    chunk = make_chunk(steps=2, envs=2, truncate_at=None, terminate_at=None,
                       behaviour_logp=np.log(mu).astype(np.float32))
    batch = learner._flatten_with_advantages(stack_chunks([chunk], [1]))
    # (1/3) / (1/6) = 2, (1/3) / (2/3) = 1/2, 1, and (1/3) / (1/3000) = 1000 held at the cap of 100
    torch.testing.assert_close(batch.lag_weights, torch.tensor([2.0, 0.5, 1.0, 100.0]))
    # at the update's start pi_theta = pi_prox, every ratio is 1: the surrogate is the weighted advantage
    advantages = torch.tensor([1.0, -2.0, 3.0, 0.01])
    losses = ppo_loss(learner.policy, learner.critic, PPOMinibatch(*batch[:4], advantages, batch.returns), cfg)
    expected = -(2.0 * 1.0 + 0.5 * -2.0 + 1.0 * 3.0 + 100.0 * 0.01) / 4
    assert math.isclose(losses["loss_policy"].item(), expected, rel_tol=1e-5)
    assert math.isclose(float(losses["lag_weight"]), (2.0 + 0.5 + 1.0 + 100.0) / 4, rel_tol=1e-5)


# --- DQN -------------------------------------------------------------------------------------------------


class Stream:
    """One actor's stream of steps over N envs, cut into chunks the way an actor's are: each chunk starts
    from the observation the last one ended in, and says how far each env's episode had got."""

    def __init__(self, actor: int = 0, envs: int = 1, seed: int = 0):
        self.actor, self.envs, self.seq = actor, envs, 0
        self.rng = np.random.default_rng(seed)
        self.obs = self.rng.uniform(-1, 1, (envs, 6)).astype(np.float32)
        self.episode_steps = np.zeros(envs, np.int64)
        self.finals: dict[tuple[int, int], np.ndarray] = {}  # (seq, row) -> final obs of env 0 there

    def chunk(self, rewards, terminated=(), truncated=(), seq: int | None = None) -> TrajectoryChunk:
        """The next chunk: rewards (T,) or (T, N); ``terminated`` and ``truncated`` list the rows where env
        0 (or every env, with one env) ends its episode."""
        rewards = np.asarray(rewards, np.float32).reshape(len(rewards), -1) * np.ones((1, self.envs), np.float32)
        steps = len(rewards)
        self.seq = self.seq if seq is None else seq
        term, trunc = np.zeros((steps, self.envs), bool), np.zeros((steps, self.envs), bool)
        term[list(terminated), 0] = True
        trunc[list(truncated), 0] = True
        later = self.rng.uniform(-1, 1, (steps, self.envs, 6))
        observations = np.concatenate([self.obs[None], later]).astype(np.float32)
        finals = self.rng.uniform(-1, 1, (int(trunc.sum()), 6)).astype(np.float32)
        for k, (t, _) in enumerate(np.argwhere(trunc)):
            self.finals[(self.seq, int(t))] = finals[k]
        chunk = TrajectoryChunk(
            run_id=RUN, actor_id=self.actor, seq=self.seq, policy_version=0, observations=observations,
            actions=self.rng.integers(0, 3, (steps, self.envs)), rewards=rewards, terminated=term, truncated=trunc,
            final_observations=finals, behaviour_logp=np.zeros((steps, self.envs), np.float32),
            episode_returns=np.zeros(0, np.float32), episode_lengths=np.zeros(0, np.int64),
            episode_steps=self.episode_steps.copy())
        done = term | trunc
        for env in range(self.envs):
            ends = np.flatnonzero(done[:, env])
            self.episode_steps[env] = steps - 1 - ends[-1] if len(ends) else self.episode_steps[env] + steps
        self.obs = observations[-1]
        self.seq += 1
        return chunk


def transitions(columns) -> list[tuple]:
    """(return, discount, terminated, next obs) of each transition, in the order stored."""
    obs, actions, returns, next_obs, terminated, discount = columns
    return [(float(r), float(d), bool(t), n) for r, d, t, n in zip(returns, discount, terminated, next_obs)]


def assert_transitions(got, expected):
    assert len(got) == len(expected), (len(got), len(expected))
    for (r, d, t, n), (r2, d2, t2, n2) in zip(got, expected):
        assert math.isclose(r, r2, rel_tol=1e-6) and math.isclose(d, d2, rel_tol=1e-6) and t == t2, \
            ((r, d, t), (r2, d2, t2))
        np.testing.assert_array_equal(n, n2)


def test_n_step_targets_run_across_chunk_boundaries_to_the_episodes_end():
    """gamma 0.5, n 3, chunks of 2 steps with rewards 1, 2 | 3, 4 | 5, 6 (a time-out at 5) | 7, 8 (the
    MDP ends at 7): a step's segment runs on into the next chunk and stops only at an episode's end."""
    stream, streams = Stream(), NStepStreams(gamma=0.5, n=3)
    first = stream.chunk([1, 2])
    assert transitions(streams.add(first)) == []  # both steps' segments run into the next chunk
    second = stream.chunk([3, 4])
    s3, s4 = second.observations[1, 0], second.observations[2, 0]
    assert_transitions(transitions(streams.add(second)), [
        (1 + 0.5 * 2 + 0.25 * 3, 0.125, False, s3),  # s0: r0 + g r1 + g^2 r2, bootstrapping from s3
        (2 + 0.5 * 3 + 0.25 * 4, 0.125, False, s4)])
    third = stream.chunk([5, 6], truncated=[0])  # the time limit cuts the episode after the step of reward 5
    final = stream.finals[(2, 0)]
    assert_transitions(transitions(streams.add(third)), [
        (3 + 0.5 * 4 + 0.25 * 5, 0.125, False, final),  # a truncation bootstraps from the final obs
        (4 + 0.5 * 5, 0.25, False, final),
        (5, 0.5, False, final)])
    fourth = stream.chunk([7, 8], terminated=[0])  # the MDP ends after the step of reward 7
    assert_transitions(transitions(streams.add(fourth)), [
        (6 + 0.5 * 7, 0.25, True, fourth.observations[1, 0]),  # the new episode's first step, across the boundary
        (7, 0.5, True, fourth.observations[1, 0])])
    # the step of reward 8 waits for the next chunk; a chunk that is not the next one breaks the stream:
    # that step is stored as the 1-step target the stream allows, and nothing is stitched across the gap
    after_gap = stream.chunk([9, 10, 11], seq=5)
    got = transitions(streams.add(after_gap))
    assert_transitions(got, [(8, 0.5, False, fourth.observations[2, 0]),  # bootstraps from the obs after seq 3
                             (9 + 0.5 * 10 + 0.25 * 11, 0.125, False, after_gap.observations[3, 0])])


def test_a_restarted_actor_and_another_actor_are_never_stitched_on():
    streams = NStepStreams(gamma=0.5, n=3)
    mine, other = Stream(actor=0, seed=1), Stream(actor=1, seed=2)
    assert transitions(streams.add(mine.chunk([1, 2]))) == []
    assert transitions(streams.add(other.chunk([100, 200]))) == []  # actor 1's own stream
    # a successor numbers on from seq 1 but starts its episodes afresh, from observations of its own
    restarted = Stream(actor=0, seed=3)
    got = transitions(streams.add(restarted.chunk([3, 4, 5], seq=1)))
    assert [r for r, *_ in got] == pytest.approx([1 + 0.5 * 2, 2, 3 + 0.5 * 4 + 0.25 * 5])
    assert [d for _, d, *_ in got] == [0.25, 0.5, 0.125]
    got = transitions(streams.add(other.chunk([300, 400])))
    assert [r for r, *_ in got] == pytest.approx([100 + 0.5 * 200 + 0.25 * 300, 200 + 0.5 * 300 + 0.25 * 400])


def test_a_stream_breaks_only_for_the_envs_that_do_not_follow_on():
    """An env whose chunk says its episode had taken other steps than the learner counted is cut; the
    actor's other envs go on."""
    streams, stream = NStepStreams(gamma=0.5, n=2), Stream(envs=2)
    streams.add(stream.chunk([1, 2]))
    chunk = stream.chunk([3, 4])
    steps = chunk.episode_steps.copy()
    steps[1] = 0
    got = transitions(streams.add(chunk._replace(episode_steps=steps)))
    # env 0: 2 + 0.5 * 3 across the boundary; env 1: 2 cut at the boundary; then both envs' first new step
    assert sorted(r for r, *_ in got) == pytest.approx(sorted([2 + 0.5 * 3, 2, 3 + 0.5 * 4, 3 + 0.5 * 4]))


def test_the_dqn_learner_replays_full_n_step_segments_across_its_actors_chunks():
    """8-step chunks and 3-step targets, no episode ending: every step stored is a 3-step transition
    (cut at each chunk's end, a quarter of them were shorter), and each actor's stream is its own."""
    cfg = get_algorithm("dqn").config(run_id=RUN, actors=2, envs_per_actor=4, chunk_steps=8, n_step=3,
                                      learning_starts=10_000, steps=100_000).validate()
    learner = get_algorithm("dqn").make_updater(cfg, ACROBOT)
    actors = [Stream(actor=a, envs=4, seed=a) for a in range(2)]
    for _ in range(5):
        for stream in actors:  # interleaved, as they arrive
            learner.observe(stream.chunk(-np.ones(8)), 0)
    # the newest 2 steps of each env of each actor wait for their next chunk
    assert learner.replay.size == 2 * 4 * (5 * 8 - 2)
    np.testing.assert_allclose(learner.replay.discount[:learner.replay.size], cfg.gamma ** 3, rtol=1e-6)
    np.testing.assert_allclose(learner.replay.returns[:learner.replay.size], -(1 + cfg.gamma + cfg.gamma ** 2),
                               rtol=1e-6)
