"""Chunks from a stranger: one that no policy or env of the run produces (behaviour log-probabilities no
policy gives, observations outside the env's space, episodes that disagree with the done cells,
another length, a sequence number far ahead) is refused and counted; floods on one key or over many
keys displace no actor's chunks and grow neither the learner's queues nor its open episodes."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.helpers import ACROBOT, EVENT_S, actor_and_learner, make_chunk, small_config, train_until, until
from zenrl.algos import get_algorithm
from zenrl.launch.lockstep import poll_until_handled
from zenrl.learner.learner import LearnerLoop
from zenrl.protocol import ProtocolError, decode_chunk, encode_chunk
from zenrl.protocol.codec import ChunkLimits
from zenrl.protocol.session import reliable_publisher

RUN = "loop-test"  # small_config's run id


def chunk_for(cfg, **overrides):
    """A valid chunk of ``cfg``'s run (Acrobot, chunk_steps x envs_per_actor), from actor 0 at version 0."""
    fields = dict(steps=cfg.chunk_steps, envs=cfg.envs_per_actor, run_id=cfg.run_id, actor_id=0, seq=0,
                  policy_version=0)
    return make_chunk(**{**fields, **overrides})


def test_a_chunk_with_a_behaviour_logp_no_policy_produces_is_refused_and_counted(tmp_path, session):
    cfg = small_config(tmp_path)
    learner = LearnerLoop(cfg, get_algorithm("ppo"), session, tmp_path)
    poisoned = chunk_for(cfg, behaviour_logp=np.full((8, 4), -100.0, np.float32))
    learner.handle(encode_chunk(poisoned))
    assert learner.admission.rejections() == {"implausible_logp": 1} and learner.env_steps == 0
    assert learner.live_values()["rejected_implausible_logp"] == 1
    # What acting policies do produce is let through: DQN's epsilon-greedy at eps 0.02 over 3 actions.
    learner.handle(encode_chunk(chunk_for(cfg, behaviour_logp=np.full((8, 4), np.log(0.02 / 3), np.float32))))
    assert learner.env_steps == 32


def test_observations_outside_the_observation_space_are_refused(tmp_path, session):
    cfg = small_config(tmp_path)
    learner = LearnerLoop(cfg, get_algorithm("ppo"), session, tmp_path)
    good = chunk_for(cfg)
    huge = good.observations.copy()
    huge[2, 1, 4] = 1e30
    learner.handle(encode_chunk(good._replace(observations=huge)))
    cosine = good.observations.copy()
    cosine[0, 0, 0] = 1.5  # a cosine
    learner.handle(encode_chunk(good._replace(seq=1, observations=cosine)))
    final = good.final_observations.copy()
    final[0, 5] = -1e30
    learner.handle(encode_chunk(good._replace(seq=2, final_observations=final)))
    assert learner.admission.rejections() == {"obs_out_of_space": 3} and learner.env_steps == 0
    edge = good.observations.copy()
    edge[0, 0] = [1, -1, 1, -1, 4 * np.pi, -9 * np.pi]  # the bounds themselves are inside
    learner.handle(encode_chunk(good._replace(seq=3, observations=edge)))
    assert learner.env_steps == 32


def test_a_chunk_of_another_length_is_refused(tmp_path, session):
    cfg = small_config(tmp_path)  # 8-step chunks
    learner = LearnerLoop(cfg, get_algorithm("ppo"), session, tmp_path)
    learner.handle(encode_chunk(chunk_for(cfg, steps=1, truncate_at=None, terminate_at=None)))
    assert learner.admission.rejections() == {"wrong_length": 1} and learner.env_steps == 0
    learner.handle(encode_chunk(chunk_for(cfg, seq=1)))
    assert learner.env_steps == 32


@pytest.mark.parametrize("algo", ["ppo", "ac"])
def test_a_short_chunk_first_in_a_batch_does_not_make_the_learner_drop_the_real_ones(algo):
    algorithm = get_algorithm(algo)
    cfg = algorithm.config(envs_per_actor=4, chunk_steps=8, batch_steps=64, **({"minibatch_size": 32}
                                                                                if algo == "ppo" else {}))
    learner = algorithm.make_updater(cfg, ACROBOT)
    short = make_chunk(steps=1, envs=4, policy_version=0, truncate_at=None, terminate_at=None)
    assert learner.observe(short, version=0) == 4  # dropped, and its steps counted
    for seq in range(2):
        assert learner.observe(make_chunk(steps=8, envs=4, seq=seq, policy_version=0), version=0) == 0
    assert learner.ready() and learner.holding == 2
    learner.update()


def test_finished_episodes_must_be_those_of_the_done_cells(tmp_path, session):
    cfg = small_config(tmp_path, stop_when_solved=True)  # Acrobot: solved at a mean return of -100
    learner = LearnerLoop(cfg, get_algorithm("ppo"), session, tmp_path)
    seqs = iter(range(100))

    def refused(chunk) -> bool:
        before = learner.admission.rejections().get("bad_episodes", 0)
        learner.handle(encode_chunk(chunk._replace(seq=next(seqs))))
        return learner.admission.rejections().get("bad_episodes", 0) == before + 1

    quiet = chunk_for(cfg, truncate_at=None, terminate_at=None)
    # 30 episodes of return 0 and no done step, four times: enough to make the run "solved"
    zeros = quiet._replace(episode_returns=np.zeros(30, np.float32), episode_lengths=np.full(30, 2, np.int64))
    assert all([refused(zeros) for _ in range(4)])
    assert learner.stats.episodes == 0 and not learner.done()
    two = chunk_for(cfg)  # a termination and a truncation
    assert refused(two._replace(episode_lengths=np.array([2**62, 9], np.int64)))  # past Acrobot's 500 steps
    # env 0 ends at t=1 and again at t=5: the second episode lasted exactly 4 steps, with a return of -4
    done = np.zeros((8, 4), bool)
    done[1, 0] = done[5, 0] = True
    honest = chunk_for(cfg, truncate_at=None, terminate_at=None, terminated=done)
    assert honest.episode_lengths.tolist() == [12, 4] and honest.episode_returns.tolist() == [-12, -4]
    for lengths, returns in (([12, 3], [-12, -4]), ([1, 4], [-12, -4]), ([12, 4], [-12, 0])):
        assert refused(honest._replace(episode_lengths=np.array(lengths, np.int64),
                                       episode_returns=np.array(returns, np.float32)))
    assert not refused(honest) and learner.stats.episodes == 2


def test_a_chunk_far_ahead_of_an_actors_seq_is_refused_and_a_nearer_one_stalls_it_only_briefly(tmp_path, session):
    cfg, actor, learner = actor_and_learner(tmp_path, session, batch_steps=64, minibatch_size=32)
    assert actor.wait_for_credit(timeout_s=EVENT_S)
    poll_until_handled(learner, 0, actor.run_chunk().seq, timeout_s=EVENT_S)
    stranger = reliable_publisher(session, learner.keys.traj(0))
    stranger.put(encode_chunk(chunk_for(cfg, seq=2**62)))
    assert until(lambda: learner.admission.rejections() == {"seq_jump": 1}, between=learner.poll)
    # Within the jump the learner allows: taken, and actor 0's own next chunks look like replays ...
    stranger.put(encode_chunk(chunk_for(cfg, seq=50)))
    poll_until_handled(learner, 0, 50, timeout_s=EVENT_S)
    # ... until the actor, told by every Progress that the learner has seq 50 of it, numbers on after it.
    assert train_until(actor, learner, lambda: learner.credit.received[0] > 50, timeout_s=EVENT_S)
    assert actor.link.counts.renumbered == 1 and learner.admission.rejections().get("duplicate_seq", 0) >= 1


def test_open_episodes_over_many_actor_ids_stay_bounded_and_evictions_are_counted():
    algorithm = get_algorithm("reinforce")
    cfg = algorithm.config(envs_per_actor=4, chunk_steps=8)
    learner = algorithm.make_updater(cfg, ACROBOT)
    lost = 0
    for actor_id in range(1000):  # 4 never-ending episodes under each of 1000 ids
        lost += learner.observe(make_chunk(steps=8, envs=4, actor_id=actor_id, seq=0, truncate_at=None,
                                           terminate_at=None), version=3)
    assembler = learner.episodes
    assert len(assembler.open) == 256 and assembler.evicted == 4000 - 256 and lost == 8 * assembler.evicted
    for seq in range(1, 70):  # one stream that never ends, far past Acrobot's 500-step limit
        learner.observe(make_chunk(steps=8, envs=4, actor_id=0, seq=seq, truncate_at=None, terminate_at=None),
                        version=3)
    assert max(sum(len(s.actions) for s in segments) for segments in assembler.open.values()) <= 500


def test_a_flood_on_one_key_does_not_displace_another_actors_chunks(tmp_path, session):
    cfg = small_config(tmp_path)
    learner = LearnerLoop(cfg, get_algorithm("ppo"), session, tmp_path, chunk_queue=16)
    real = reliable_publisher(session, learner.keys.traj(0))
    for seq in range(5):
        real.put(encode_chunk(chunk_for(cfg, seq=seq)))
    flood = reliable_publisher(session, learner.keys.traj(9))
    rogue = reliable_publisher(session, learner.keys.prefix + "/traj/rogue")
    for i in range(300):
        flood.put(encode_chunk(chunk_for(cfg, actor_id=9, seq=i)))
        rogue.put(b"x" * 100)
    assert until(lambda: learner.inbox.dropped_oldest + len(learner.inbox) >= 305)
    spoofed = reliable_publisher(session, learner.keys.traj(3))
    spoofed.put(encode_chunk(chunk_for(cfg, actor_id=0, seq=99)))  # actor 0's id on actor 3's key
    assert until(lambda: learner.inbox.dropped_oldest + len(learner.inbox) >= 306)
    while learner.poll():
        pass
    assert learner.stats.chunks_by_actor[0] == 5  # every one of the real actor's chunks
    assert learner.admission.rejections() == {"bad_key": 300, "wrong_key": 1}
    assert learner.inbox.dropped_oldest == 306 - 16  # all of them the flooder's


RUN_LIMITS = ChunkLimits.for_run(RUN, 6, 3, 4, 3, (-1, -1, -1, -1, -4 * np.pi, -9 * np.pi),
                                 (1, 1, 1, 1, 4 * np.pi, 9 * np.pi), 500)


@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_fuzz_done_cells_episodes_and_observations_under_a_runs_limits(data):
    """Any done cells, any episode list, any observations: a chunk that decodes under the run's limits
    holds one episode per done cell, none too long, and observations inside the space; nothing but
    ProtocolError is raised."""
    masks = st.lists(st.booleans(), min_size=12, max_size=12).map(lambda b: np.array(b).reshape(4, 3))
    terminated, truncated = data.draw(masks), data.draw(masks)
    done = terminated | truncated
    chunk = make_chunk(steps=4, envs=3, run_id=RUN, terminated=terminated, truncated=truncated & ~terminated,
                       final_observations=np.zeros((int((truncated & ~terminated).sum()), 6), np.float32))
    if data.draw(st.booleans()):  # episodes of any count, length and return
        count = data.draw(st.integers(0, 14))
        chunk = chunk._replace(
            episode_returns=np.array(data.draw(st.lists(st.floats(-600, 600, width=32), min_size=count,
                                                        max_size=count)), np.float32),
            episode_lengths=np.array(data.draw(st.lists(st.integers(1, 2**62), min_size=count, max_size=count)),
                                     np.int64))
    if data.draw(st.booleans()):
        obs = chunk.observations.copy()
        obs.reshape(-1)[data.draw(st.integers(0, obs.size - 1))] = data.draw(st.floats(width=32, allow_nan=False))
        chunk = chunk._replace(observations=obs)
    try:
        decoded = decode_chunk(encode_chunk(chunk), RUN_LIMITS)
    except ProtocolError:
        return
    assert len(decoded.episode_lengths) == int(done.sum()) and decoded.episode_lengths.max(initial=0) <= 500
    assert (np.abs(decoded.observations[..., :4]) <= 1).all()


def test_an_inbox_flooded_with_distinct_keys_keeps_no_more_queues_than_payloads(session):
    from zenrl.protocol.session import BoundedInbox
    inbox = BoundedInbox(session, "zenrl/inbox-test/**", capacity=8, max_bytes=100)  # every key its own source
    publishers = [reliable_publisher(session, f"zenrl/inbox-test/k{i}") for i in range(200)]
    for publisher in publishers:
        publisher.put(b"x")
    assert until(lambda: inbox.dropped_oldest == 192)
    assert len(inbox) == 8 and len(inbox._queues) == 8
    assert [inbox.try_recv() for _ in range(9)] == [b"x"] * 8 + [None]
