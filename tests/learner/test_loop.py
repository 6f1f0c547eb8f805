"""The actor-learner loop on one in-process Zenoh session: chunks, weights, backpressure, validation."""
from __future__ import annotations

import time

import numpy as np
import pytest
import torch

from tests.helpers import (
    ACROBOT,
    EVENT_S,
    FakeClock,
    actor_and_learner,
    free_endpoint,
    heartbeats,
    make_chunk,
    policy_arrays,
    small_config,
    train_until,
    until,
)
from zenrl.actors import link
from zenrl.actors.actor import Actor
from zenrl.algos import get_algorithm
from zenrl.launch.lockstep import poll_until_handled
from zenrl.learner.learner import LearnerLoop
from zenrl.learner.roster import SILENT_S
from zenrl.learner.updating import STALL_S
from zenrl.protocol import encode_chunk
from zenrl.protocol.session import open_session


def next_sample(subscriber, timeout_s: float = EVENT_S):
    deadline = time.monotonic() + timeout_s
    while (sample := subscriber.try_recv()) is None:
        assert time.monotonic() < deadline, "nothing arrived"
        time.sleep(0.001)
    return sample


def test_actor_waits_for_weights_then_adopts_each_newer_version(tmp_path, session):
    cfg = small_config(tmp_path, batch_steps=64, minibatch_size=32)
    algorithm = get_algorithm("ppo")
    actor = Actor(cfg, algorithm, session, 0, 1)
    actor.poll_learner()
    assert actor.version == -1 and not actor.has_credit()  # no weights, no acting
    learner = LearnerLoop(cfg, algorithm, session, tmp_path)
    assert actor.wait_for_weights(timeout_s=EVENT_S) and actor.version == 0
    versions = []
    for _ in range(6):
        actor.catch_up(learner.version, learner.credit.consumed.get(0, -1), timeout_s=EVENT_S)
        chunk = actor.run_chunk()
        versions.append(chunk.policy_version)
        poll_until_handled(learner, 0, chunk.seq, timeout_s=EVENT_S)
    assert versions == [0, 0, 1, 1, 2, 2]  # 32-step chunks, 64-step batches: new weights every second chunk
    for name, value in learner.updater.policy.state_dict().items():  # the actor holds the learner's weights
        if learner.version == actor.version:
            torch.testing.assert_close(actor.policy.state_dict()[name], value)


def test_actor_stops_at_its_credit_window_until_the_learner_consumes(tmp_path, session):
    _, actor, learner = actor_and_learner(tmp_path, session, batch_steps=64, minibatch_size=32, lead_chunks=1)
    assert actor.wait_for_credit(timeout_s=EVENT_S)
    published = 0
    while actor.has_credit():
        actor.run_chunk()
        published += 1
    assert published == actor.credit.window == 2 + 1  # its share of one 2-chunk batch, plus lead 1
    poll_until_handled(learner, 0, published - 1, timeout_s=EVENT_S)
    assert actor.wait_for_credit(timeout_s=EVENT_S) and actor.credit.consumed >= 1


def test_an_actor_told_to_stop_leaves_its_wait_for_credit_at_the_next_poll(tmp_path, session, monkeypatch):
    """After the learner's Stop an actor has no credit, and obeys the Stop only once the learner has been
    quiet for STOP_CONFIRM_S; a stop request (a supervised actor's, from its supervisor) ends that wait at
    the poll it arrives at. The Stop is never confirmed here, however slowly the polls come."""
    monkeypatch.setattr(link, "STOP_CONFIRM_S", float("inf"))
    _, actor, learner = actor_and_learner(tmp_path, session)
    assert actor.wait_for_credit(timeout_s=EVENT_S)
    learner.stop_actors()  # as the learner's finish does
    assert until(lambda: actor.link.stop.pending, between=actor.poll_learner)
    keep_going = iter([True, True, False])  # the request arrives at the wait's third poll
    assert not actor.wait_for_credit(timeout_s=EVENT_S, keep_going=lambda: next(keep_going))
    assert next(keep_going, "all asked") == "all asked"  # the wait asked at every poll, and ended at the third


def test_chunks_carry_truncation_final_obs_and_episode_returns(tmp_path, session):
    _, actor, _ = actor_and_learner(tmp_path, session)
    assert actor.wait_for_weights(timeout_s=EVENT_S)
    actor.env.elapsed_steps[1] = 497  # env 1 hits the 500-step limit on the chunk's third step
    actor.builder.running_length[1] = 497
    actor.builder.running_return[1] = -497.0
    chunk = actor.run_chunk()
    assert chunk.truncated[2, 1] and chunk.truncated.sum() == 1
    assert chunk.final_observations.shape == (1, 6)
    assert not np.allclose(chunk.final_observations[0], chunk.observations[3, 1])  # the next row is a new episode
    assert -500.0 in chunk.episode_returns.tolist() and 500 in chunk.episode_lengths.tolist()
    np.testing.assert_array_equal(chunk.next_observations()[2, 1], chunk.final_observations[0])


def test_learner_counts_rejections_and_ignores_replays(tmp_path, session):
    cfg = small_config(tmp_path)
    learner = LearnerLoop(cfg, get_algorithm("ppo"), session, tmp_path)
    good = make_chunk(steps=8, envs=4, run_id=cfg.run_id, seq=0, policy_version=0)
    learner.handle(encode_chunk(good))
    learner.handle(encode_chunk(good))  # the same seq again
    learner.handle(encode_chunk(good._replace(seq=1, policy_version=5)))  # a version the learner never made
    learner.handle(b"not msgpack at all")
    learner.handle(encode_chunk(good._replace(seq=2, rewards=np.full((8, 4), np.nan, np.float32))))
    assert learner.env_steps == 32
    assert dict(learner.admission.rejected) == {"duplicate_seq": 1, "future_version": 1, "malformed": 1,
                                                "not_finite": 1}
    live = learner.live_values()  # what the learner's metrics messages carry
    assert live["rejected"] == 4 and live["rejected_malformed"] == 1 and live["rejected_duplicate_seq"] == 1


def test_stale_on_policy_chunks_are_dropped_and_counted(tmp_path, session):
    cfg = small_config(tmp_path, max_policy_lag=0, batch_steps=64, minibatch_size=32)
    learner = LearnerLoop(cfg, get_algorithm("ppo"), session, tmp_path)
    learner.stats.version = 3
    learner.handle(encode_chunk(make_chunk(steps=8, envs=4, run_id=cfg.run_id, seq=0, policy_version=2)))
    assert learner.stats.dropped_chunks == 1 and learner.updater.holding == 0
    learner.handle(encode_chunk(make_chunk(steps=8, envs=4, run_id=cfg.run_id, seq=1, policy_version=3)))
    assert learner.stats.dropped_chunks == 1 and learner.updater.holding == 1


def learner_holding_a_chunk(tmp_path, session, **options) -> tuple[LearnerLoop, FakeClock]:
    """A PPO learner of two actors on a fake clock, holding one chunk of actor 0's: a 32nd of its batch."""
    cfg = small_config(tmp_path, actors=2, batch_steps=1024, minibatch_size=32)
    clock = FakeClock()
    learner = LearnerLoop(cfg, get_algorithm("ppo"), session, tmp_path, clock=clock, **options)
    learner.handle(encode_chunk(make_chunk(steps=8, envs=4, run_id=cfg.run_id, actor_id=0, seq=0, policy_version=0)))
    return learner, clock


def test_partial_batch_is_used_when_data_stops_coming(tmp_path, session):
    learner, clock = learner_holding_a_chunk(tmp_path, session)
    clock.advance(STALL_S * 0.99)
    learner.poll()
    assert learner.updates == 0
    clock.advance(STALL_S * 0.02)  # as if the actors died STALL_S ago
    learner.poll()
    assert learner.updates == 1 and learner.version == 1


def test_in_lockstep_a_partial_batch_waits_for_every_actor_however_long_one_is_starved(tmp_path, session):
    """A loaded machine can keep an in-process actor from stepping for seconds: the lockstep's learner
    waits for it, so that its seeded run learns the same, and updates on the partial batch once every
    lockstep actor has its whole window here (by their ids: no liveliness token is declared here)."""
    learner, clock = learner_holding_a_chunk(tmp_path, session, lockstep_actors=[0, 1])
    learner.credit.window = 1  # a chunk each: windows that hold less than a batch, so that the batch stays partial
    clock.advance(3600.0)  # actor 0 is at its window; actor 1 has not stepped for an hour of the loop's clock
    learner.poll()
    assert learner.updates == 0 and learner.updater.holding == 1
    learner.handle(encode_chunk(make_chunk(steps=8, envs=4, run_id=learner.cfg.run_id, actor_id=1, seq=0,
                                           policy_version=0)))
    learner.poll()
    assert learner.updates == 1 and learner.updater.holding == 0


@pytest.mark.parametrize("algo", ["dqn", "qrdqn", "reinforce", "ac", "ppo"])
def test_learner_state_survives_a_weights_only_checkpoint(tmp_path, algo):
    import io
    cfg = get_algorithm(algo).config(run_dir=str(tmp_path))
    first = get_algorithm(algo).make_updater(cfg, ACROBOT)
    buffer = io.BytesIO()
    torch.save(first.state_dict(), buffer)
    buffer.seek(0)
    second = get_algorithm(algo).make_updater(cfg, ACROBOT)
    second.load_state_dict(torch.load(buffer, weights_only=True))
    for name, value in first.policy.state_dict().items():
        torch.testing.assert_close(second.policy.state_dict()[name], value)


def test_held_weights_adopt_each_version_as_sent_and_keep_no_reference_to_the_message():
    from zenrl.actors.link import HeldWeights, LinkCounts
    from zenrl.protocol import Weights
    algorithm = get_algorithm("dqn")  # a QPolicy: parameters and the normalizer's buffers
    cfg = algorithm.config()
    held = HeldWeights(algorithm.make_policy(cfg, 6, 3), lambda: np.zeros((4, 6), np.float32), LinkCounts())
    for version in (1, 2, 3):  # into the spare network, then the other one, then the first again
        torch.manual_seed(version)
        sent = {k: v.numpy().copy() for k, v in algorithm.make_policy(cfg, 6, 3).state_dict().items()}
        sent["normalizer.count"] = np.array(float(version), np.float32)
        held.consider(Weights("run", version, 0, sent))
        assert held.version == version
        kept = {k: v.clone() for k, v in held.policy.state_dict().items()}
        assert kept.keys() == sent.keys()
        assert all(torch.equal(kept[k], torch.from_numpy(sent[k])) for k in sent)
        for array in sent.values():
            array.fill(7.0)  # the message's buffer is reused: the policy must not see it
        assert all(torch.equal(held.policy.state_dict()[k], kept[k]) for k in kept)


def test_actor_rejects_weights_that_do_not_fit_or_are_not_finite_and_keeps_its_own(tmp_path, session):
    from zenrl.protocol import Weights, decode_metrics, encode_weights
    from zenrl.protocol.session import reliable_publisher
    cfg, actor, learner = actor_and_learner(tmp_path, session)
    assert actor.wait_for_weights(timeout_s=EVENT_S)
    before = {k: v.clone() for k, v in actor.policy.state_dict().items()}
    good = policy_arrays(learner)
    name = next(iter(good))
    wrong_shape = {**good, name: np.zeros((3, 3), np.float32)}
    missing = {k: v for k, v in good.items() if k != name}
    not_finite = {**good, name: np.full_like(good[name], np.nan)}
    publisher = reliable_publisher(session, learner.keys.weights)
    metrics = session.declare_subscriber(learner.keys.metrics("actor", "0"))
    for refused, arrays in enumerate((wrong_shape, missing, not_finite), start=1):
        publisher.put(encode_weights(Weights(cfg.run_id, 99, 0, arrays)))
        assert until(lambda: actor.link.counts.rejected_weights == refused, between=actor.poll_learner)
    assert actor.link.counts.rejected_weights == 3 and actor.version == 0
    for k, v in actor.policy.state_dict().items():
        torch.testing.assert_close(v, before[k])
    actor.metrics.last_put -= 10.0
    actor.run_chunk()  # keeps acting with the weights it had, and says what it refused
    assert decode_metrics(next_sample(metrics).payload.to_bytes()).values["rejected_weights"] == 3


def test_learner_memory_stays_bounded_when_an_actor_floods_it(tmp_path):
    """A publisher that ignores its credit window, over TCP, far faster than the learner consumes:
    the inbox drops its oldest chunks and counts them, and the learner's memory stays flat."""
    import threading

    from zenrl.protocol import keys_for
    from zenrl.protocol.session import reliable_publisher

    def rss_mb() -> float:
        for line in open("/proc/self/status"):
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
        raise RuntimeError("no VmRSS")

    endpoint = free_endpoint()
    cfg = small_config(tmp_path, envs_per_actor=32, chunk_steps=32)
    flood = 20_000  # 20,000 chunks of ~45 KB: 0.9 GB if nothing were dropped
    payloads = [encode_chunk(make_chunk(steps=32, envs=32, run_id=cfg.run_id, seq=i, policy_version=0,
                                        truncate_at=None, terminate_at=None)) for i in range(64)]
    with open_session(listen=[endpoint]) as learner_session, open_session(connect=[endpoint]) as flood_session:
        learner = LearnerLoop(cfg, get_algorithm("ppo"), learner_session, tmp_path, chunk_queue=64)
        publisher = reliable_publisher(flood_session, keys_for(cfg.run_id).traj(0))
        while not publisher.matching_status.matching:  # until the learner's subscription has reached us
            time.sleep(0.01)
        sent = threading.Event()

        def publish():
            for i in range(flood):
                publisher.put(payloads[i % len(payloads)])
            sent.set()
        baseline = rss_mb()
        threading.Thread(target=publish, daemon=True).start()
        peak = baseline
        while not sent.is_set():
            learner.poll(max_chunks=1)  # a learner far slower than its inbox fills
            peak = max(peak, rss_mb())
            assert len(learner.inbox) <= 64
            time.sleep(0.002)
        def delivered() -> int:  # every chunk that arrived is handled, still queued, or dropped
            handled = sum(learner.stats.chunks_by_actor.values()) + sum(learner.admission.rejected.values())
            return handled + len(learner.inbox) + learner.inbox.dropped_oldest
        assert until(lambda: delivered() == flood), delivered()  # the last ones may still be in flight
        assert learner.live_values()["inbox_chunks"] == len(learner.inbox) > 0  # the queue, as watchers see it
    assert peak - baseline < 150, f"learner grew from {baseline:.0f} MB to {peak:.0f} MB"
    assert learner.inbox.dropped_oldest > flood // 2


def test_learner_sees_actors_alive_by_their_tokens_and_names_the_silent_ones(tmp_path, session):
    clock = FakeClock()
    _, actor, learner = actor_and_learner(tmp_path, session, clock=clock)  # its first weights reach the actor
    assert until(lambda: learner.roster.actors_alive) and learner.roster.actors_alive == {"0"}
    assert actor.wait_for_weights(timeout_s=EVENT_S)
    actor.run_chunk()
    assert until(lambda: learner.poll() or 0 in learner.credit.received)
    clock.advance(SILENT_S)
    assert learner.roster.silent_actors() == []
    clock.advance(1.0)  # its last chunk came SILENT_S and a second ago
    assert learner.roster.silent_actors() == ["0"] and learner.live_values()["actors_silent"] == 1
    actor.alive_token.undeclare()  # the actor's session went away
    assert until(lambda: not learner.roster.actors_alive)
    assert learner.roster.actors_alive == set() and learner.live_values()["actors_alive"] == 0


class DroppingPublisher:
    """What a broken connection does to an actor's chunks: they go nowhere."""

    def put(self, payload) -> None:
        pass


def test_chunks_lost_with_a_broken_connection_stop_counting_against_credit_once_the_learner_is_back(
        tmp_path, session):
    _, actor, learner = actor_and_learner(tmp_path, session, batch_steps=64, minibatch_size=32, lead_chunks=1)
    assert actor.wait_for_credit(timeout_s=EVENT_S)
    delivering, actor.chunk_pub = actor.chunk_pub, DroppingPublisher()
    while actor.has_credit():
        actor.run_chunk()
    assert actor.credit.seq == actor.credit.window == 3
    deadline = time.monotonic() + 1.5  # three heartbeats: Progress keeps coming, but nothing was received
    while time.monotonic() < deadline:
        heartbeats(learner, actor)
    assert not actor.has_credit() and learner.updates == 0  # without a reconnect, stuck for good

    # The learner's liveliness token goes and comes back, as a client sees it across a reconnection.
    learner.outbox.alive_token.undeclare()
    learner.outbox.alive_token = session.liveliness().declare_token(learner.keys.alive("learner", "0"))
    actor.chunk_pub = delivering
    assert until(actor.has_credit, between=lambda: heartbeats(learner, actor))
    assert actor.link.counts.reconnects == 1 and actor.credit.lost == 3 and actor.has_credit()
    assert train_until(actor, learner, lambda: learner.updates >= 2)
    assert learner.updates >= 2 and not learner.admission.rejections()  # training goes on; no chunk was refused
    assert actor.credit.outstanding < actor.credit.window


def test_a_restarted_actor_numbers_its_chunks_on_from_its_predecessor(tmp_path, session):
    cfg, first, learner = actor_and_learner(tmp_path, session, batch_steps=64, minibatch_size=32)
    assert first.wait_for_credit(timeout_s=EVENT_S)
    for _ in range(5):
        chunk = first.run_chunk()
        poll_until_handled(learner, 0, chunk.seq, timeout_s=EVENT_S)
    assert learner.credit.received[0] == 4
    first.alive_token.undeclare()  # killed

    algorithm = get_algorithm("ppo")  # the restarts', as actor_and_learner's first
    second = Actor(cfg, algorithm, session, 0, 1)
    replay = second.obs.copy()  # where a restarted actor used to start: its predecessor's first states
    assert not second.has_credit()  # not before a Progress has said where the first one stopped
    assert until(second.has_credit, between=lambda: heartbeats(learner, second))
    assert second.credit.seq == 5
    # what the learner holds
    assert second.credit.outstanding == learner.credit.received[0] - learner.credit.consumed.get(0, -1)
    chunk = second.run_chunk()
    poll_until_handled(learner, 0, chunk.seq, timeout_s=EVENT_S)
    assert learner.credit.received[0] == 5 and not learner.admission.rejections()
    # It starts its own episodes from seeds of its own, and says they start here
    assert not np.allclose(chunk.observations[0], replay)
    assert (chunk.episode_steps == 0).all()
    third = Actor(cfg, algorithm, session, 0, 1)
    assert until(third.has_credit, between=lambda: heartbeats(learner, third))
    assert third.credit.seq == 6 and not np.allclose(third.obs, chunk.observations[0])  # each restart its own


def test_actors_follow_a_restarted_learner_even_to_an_older_weights_version(tmp_path, session):
    cfg = small_config(tmp_path, batch_steps=64, minibatch_size=32)
    algorithm = get_algorithm("ppo")
    actor = Actor(cfg, algorithm, session, 0, 1)
    (tmp_path / "first").mkdir(), (tmp_path / "second").mkdir()
    first = LearnerLoop(cfg, algorithm, session, tmp_path / "first")
    assert train_until(actor, first, lambda: first.version >= 3)
    first.outbox.alive_token.undeclare()  # the learner dies; a new one starts under the same run id, at version 0
    second = LearnerLoop(cfg, algorithm, session, tmp_path / "second")
    assert train_until(actor, second, lambda: second.updates >= 2)
    assert actor.link.counts.reconnects == 1 and second.updates >= 2 and not second.admission.rejections()
    assert actor.version == second.version < 3


def test_in_process_actors_sample_from_their_own_streams_and_leave_torchs_global_one_alone(tmp_path, session):
    """In one process, actors seeded torch's global generator one after the other (and the learner
    again after them), so each actor's own seed had no effect on what it sampled."""
    import torch
    cfg = small_config(tmp_path)
    algorithm = get_algorithm(cfg.algo)
    actors = [Actor(cfg, algorithm, session, i, 2) for i in range(2)]
    obs = torch.zeros(2048, 6)  # all-zero observations: uniform probabilities whatever the initial weights
    state = torch.get_rng_state()
    draws = [a.policy.act(obs, 0, generator=a.rng).actions for a in actors]
    assert torch.equal(torch.get_rng_state(), state)
    assert not torch.equal(draws[0], draws[1])
    again = Actor(cfg, algorithm, session, 1, 2)
    assert torch.equal(again.policy.act(obs, 0, generator=again.rng).actions, draws[1])  # its seed decides


def test_periodic_work_is_due_by_time_however_full_the_queue(tmp_path, session, monkeypatch):
    """With actors a share ahead the inbox is rarely empty: heartbeats and metrics must still go out on
    time while a poll works through a long queue, not once it has handled its max_chunks. The learner's
    clock is the test's: each chunk takes 0.05 s of it, however busy the machine."""
    from zenrl.learner import learner as learner_module
    clock = FakeClock()
    learner = LearnerLoop(small_config(tmp_path), get_algorithm("ppo"), session, tmp_path, clock=clock)
    metrics_at, heartbeats_at = [], []
    monkeypatch.setattr(learner.outbox, "metrics", lambda values: metrics_at.append(clock()))
    monkeypatch.setattr(learner.outbox, "resend_weights", lambda: heartbeats_at.append(clock()))
    monkeypatch.setattr(learner.inbox, "try_recv_from", lambda: (0, b"not a chunk"))  # a queue that never empties
    handle = learner.handle
    monkeypatch.setattr(learner, "handle", lambda payload, source=None: (clock.advance(0.05), handle(payload, source)))
    started = clock()
    assert learner.poll(max_chunks=64) == 64  # 3.2 s of handling
    assert clock() - started == pytest.approx(3.2) and learner.admission.rejections() == {"malformed": 64}
    assert len(metrics_at) >= int(3.2 / learner_module.METRICS_S) and len(heartbeats_at) >= 5
    gaps = np.diff([started, *metrics_at])
    assert gaps.max() <= learner_module.METRICS_S + 0.05 + 1e-9, gaps


def test_an_actor_that_joins_gets_the_weights_and_progress_at_once(tmp_path, session, monkeypatch):
    """The learner re-sends its weights and Progress when an actor's token appears, not only at its heartbeat:
    with the heartbeat an hour away, an actor that joins after the learner's first broadcast can still act."""
    from zenrl.learner import learner as learner_module
    monkeypatch.setattr(learner_module, "HEARTBEAT_S", 3600.0)
    cfg = small_config(tmp_path)
    algorithm = get_algorithm("ppo")
    learner = LearnerLoop(cfg, algorithm, session, tmp_path)
    learner.poll(max_wait_s=0.05)
    learner.poll(max_wait_s=0.05)  # the loop's first heartbeat is behind it
    actor = Actor(cfg, algorithm, session, 0, 1)
    assert until(lambda: actor.has_credit(), between=lambda: heartbeats(learner, actor)), \
        "an actor that joined after the first broadcast got no weights or Progress before the next heartbeat"
    assert actor.version == 0


def test_the_learner_ends_the_run_when_its_actors_are_gone_for_a_while(tmp_path, session, capsys):
    cfg = small_config(tmp_path)
    clock = FakeClock()  # the seconds without actors are the clock's: a busy machine takes none of them
    learner = LearnerLoop(cfg, get_algorithm("ppo"), session, tmp_path, clock=clock)
    learner.roster.no_actors_s = 0.3
    assert not learner.done()  # no actor yet: a learner waits for its first
    clock.advance(0.4)
    assert not learner.done()
    token = session.liveliness().declare_token(learner.keys.alive("actor", "0"))
    assert until(lambda: learner.roster.actors_alive == {"0"})
    clock.advance(0.4)
    assert not learner.done()
    token.undeclare()  # every actor went (a stranger's Stop ends them all with exit 0)
    assert until(lambda: not learner.roster.actors_alive)
    assert not learner.done()
    clock.advance(0.2)
    assert not learner.done()
    clock.advance(0.2)
    assert learner.done()
    assert "no live actors" in capsys.readouterr().err
    summary = learner.finish("processes", 1)
    assert summary["stopped_by"] == "no live actors for 0.3 s"
