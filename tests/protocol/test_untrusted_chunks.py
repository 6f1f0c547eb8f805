"""One well-formed message from a stranger (issue 14, part B): each is refused, or cannot do lasting harm.

Every test here failed on the code before the fix it names."""
from __future__ import annotations

import csv
import json
import threading
import time

import msgpack
import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.helpers import ACROBOT, EVENT_S, free_endpoint, make_chunk, training_and_its_record
from tests.helpers import heartbeats, small_config, train_until, until
from zenrl.actors.actor import Actor
from zenrl.actors.link import WEIGHTS_DISAGREE_S
from zenrl.algos import get_algorithm
from zenrl.algos.base import clip_and_step
from zenrl.algos.config import actor_limits
from zenrl.algos.networks import ObservationNormalizer
from zenrl.launch.watch import live_line
from zenrl.learner.learner import LearnerLoop
from zenrl.protocol import (
    SCHEMA_VERSION,
    Metrics,
    Progress,
    ProtocolError,
    RunConfig,
    Stop,
    Weights,
    check_run_id,
    decode_chunk,
    decode_metrics,
    decode_progress,
    decode_run_config,
    encode_chunk,
    encode_metrics,
    encode_progress,
    encode_run_config,
    encode_stop,
    encode_weights,
    keys_for,
)
from zenrl.protocol.codec import ChunkLimits
from zenrl.protocol.session import open_session, reliable_publisher

RUN = "loop-test"  # small_config's run id


def pump(step, seconds: float) -> None:
    """Call ``step`` for ``seconds``: in-session deliveries take well under a millisecond."""
    until(lambda: False, timeout_s=seconds, between=step)


def chunk_for(cfg, **overrides):
    """A valid chunk of ``cfg``'s run (Acrobot, chunk_steps x envs_per_actor), from actor 0 at version 0."""
    fields = dict(steps=cfg.chunk_steps, envs=cfg.envs_per_actor, run_id=cfg.run_id, actor_id=0, seq=0,
                  policy_version=0)
    return make_chunk(**{**fields, **overrides})


# --- 7: behaviour log-probabilities, and non-finite updates -----------------------------------------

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


def test_a_non_finite_loss_skips_the_update_is_counted_and_never_reaches_the_weights():
    algorithm = get_algorithm("ppo")
    cfg = algorithm.config(envs_per_actor=4, chunk_steps=8, batch_steps=32, minibatch_size=16, epochs=2)
    learner = algorithm.make_updater(cfg, ACROBOT)
    before = {k: v.clone() for k, v in learner.policy.state_dict().items()}
    # Past the decoder (defence in depth): rewards near float32's limit sum to inf returns, and the loss NaN.
    chunk = make_chunk(steps=8, envs=4, policy_version=0, rewards=np.full((8, 4), 3e38, np.float32))
    learner.observe(chunk, version=0)
    assert learner.ready()
    learner.update()
    assert learner.skipped_updates == 4  # 2 epochs x 2 minibatches, every one skipped
    for name, value in learner.policy.state_dict().items():
        if not name.startswith("normalizer."):  # the statistics of the (valid) observations do move
            torch.testing.assert_close(value, before[name])


def test_clip_and_step_skips_a_non_finite_loss_and_a_non_finite_gradient():
    weight = torch.nn.Parameter(torch.ones(3))
    optimizer = torch.optim.SGD([weight], lr=0.1)
    assert clip_and_step(optimizer, (weight * float("nan")).sum(), [weight], 1.0) is None
    # A finite loss whose gradient is infinite: d sqrt(x) / dx at 0.
    assert clip_and_step(optimizer, torch.sqrt(weight - weight.detach()).sum(), [weight], 1.0) is None
    torch.testing.assert_close(weight.detach(), torch.ones(3))
    assert clip_and_step(optimizer, weight.sum(), [weight], 1.0) is not None
    assert (weight.detach() < 1).all()


@pytest.mark.parametrize("max_norm", [0.05, 100.0])  # clipping, and a norm under the limit
def test_clip_and_step_clips_as_torch_clip_grad_norm_does_bit_for_bit(max_norm):
    nets = []
    for _ in range(2):
        torch.manual_seed(0)
        nets.append(torch.nn.Sequential(torch.nn.Linear(6, 64), torch.nn.Tanh(), torch.nn.Linear(64, 3)))
    x = torch.randn(256, 6, generator=torch.Generator().manual_seed(1))
    ours, theirs = nets
    norm = clip_and_step(torch.optim.SGD(ours.parameters(), lr=0.1), ours(x).pow(2).mean(), ours.parameters(), max_norm)
    theirs(x).pow(2).mean().backward()
    expected = torch.nn.utils.clip_grad_norm_(theirs.parameters(), max_norm)
    torch.optim.SGD(theirs.parameters(), lr=0.1).step()
    assert norm == float(expected)
    assert all(torch.equal(a, b) for a, b in zip(ours.parameters(), theirs.parameters()))


def test_clip_and_step_takes_a_single_tensor_and_a_loss_that_reaches_none_of_its_parameters():
    weight = torch.nn.Parameter(torch.ones(3))
    assert clip_and_step(torch.optim.SGD([weight], lr=0.1), (3 * weight).sum(), weight, 1.0) == pytest.approx(3 ** 1.5)
    assert (weight.detach() < 1).all()
    # As clip_grad_norm_: a norm of 0, nothing clipped, and the optimizer still steps what it holds
    clipped, other = torch.nn.Parameter(torch.ones(3)), torch.nn.Parameter(torch.ones(3))
    assert clip_and_step(torch.optim.SGD([clipped, other], lr=0.1), other.sum(), [clipped], 1.0) == 0.0
    assert torch.equal(clipped.detach(), torch.ones(3)) and torch.equal(other.detach(), torch.full((3,), 0.9))


# --- 8: observations, and the normalizer ----------------------------------------------------------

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


def test_the_normalizer_ignores_non_finite_rows_and_batches_that_would_overflow_it():
    rng = np.random.default_rng(0)
    clean = torch.as_tensor(rng.normal(size=(50, 3)), dtype=torch.float32)
    reference, normalizer = ObservationNormalizer(3), ObservationNormalizer(3)
    reference.update(clean)
    dirty = torch.cat([clean[:20], torch.tensor([[float("nan"), 0, 0], [0, float("inf"), 0]]), clean[20:]])
    normalizer.update(dirty)
    torch.testing.assert_close(normalizer.mean, reference.mean)
    torch.testing.assert_close(normalizer.var, reference.var)
    assert normalizer.count.item() == 50
    normalizer.update(torch.tensor([[1e30, 0.0, 0.0], [0.0, 1.0, 2.0]]))  # variance ~1e60: inf in float32
    torch.testing.assert_close(normalizer.var, reference.var)
    assert torch.isfinite(normalizer(torch.zeros(1, 3))).all()


# --- 9: chunk length ------------------------------------------------------------------------------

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


# --- 10: finished episodes ------------------------------------------------------------------------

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


# --- 11: weights that overflow ---------------------------------------------------------------------

def test_an_actor_refuses_finite_weights_that_give_non_finite_outputs(tmp_path, session):
    cfg = small_config(tmp_path)
    algorithm = get_algorithm("ppo")
    actor = Actor(cfg, algorithm, session, 0, 1)
    learner = LearnerLoop(cfg, algorithm, session, tmp_path)
    assert actor.wait_for_weights(timeout_s=EVENT_S)
    arrays = {k: v.numpy().copy() for k, v in learner.updater.policy.state_dict().items()}
    output = arrays["logits_net.4.weight"]  # logits of +-inf: act() then raised on NaN probabilities
    output[::2], output[1::2] = 3e38, -3e38
    reliable_publisher(session, learner.keys.weights).put(encode_weights(Weights(cfg.run_id, 1, 0, arrays)))
    assert until(lambda: actor.link.counts.rejected_weights == 1, between=actor.poll_learner)
    assert actor.version == 0
    chunk = actor.run_chunk()  # acts on with the weights it had
    assert np.isfinite(chunk.behaviour_logp).all()


# --- 12: versions and sequence numbers -------------------------------------------------------------

@pytest.mark.parametrize("consumed, received", [
    ({0: 2**64 - 1}, {}), ({}, {0: 2**62}), ({0: 2**62}, {0: 2**62}), ({5000: 1}, {}), ({0: -2}, {}),
])
def test_progress_is_capped_as_chunks_are(consumed, received):
    payload = msgpack.packb({"schema": SCHEMA_VERSION, "kind": "progress", "run_id": RUN, "version": 0,
                             "env_steps": 0, "consumed": [[a, s] for a, s in consumed.items()],
                             "received": [[a, s] for a, s in received.items()]})
    with pytest.raises(ProtocolError) as caught:
        decode_progress(payload, RUN)
    assert caught.value.reason == "out_of_range"


def test_an_actor_ignores_progress_that_claims_more_than_it_sent(tmp_path, session):
    cfg = small_config(tmp_path, batch_steps=64, minibatch_size=32)
    algorithm = get_algorithm("ppo")
    actor = Actor(cfg, algorithm, session, 0, 1)
    learner = LearnerLoop(cfg, algorithm, session, tmp_path)
    assert actor.wait_for_credit(timeout_s=EVENT_S)
    actor.run_chunk()
    actor.run_chunk()
    forged = reliable_publisher(session, learner.keys.progress)
    claims = ((2**61, 2**61), (1, 0), (5, 5))  # far beyond, consumed > received, beyond
    for ignored, (consumed, received) in enumerate(claims, start=1):
        forged.put(encode_progress(Progress(cfg.run_id, 0, 0, {0: consumed}, {0: received})))
        assert until(lambda: actor.link.counts.ignored_progress == ignored, between=actor.poll_learner)
        assert actor.credit.consumed == -1 and actor.credit.outstanding == 2  # the window still counts both chunks
    assert actor.link.counts.ignored_progress == 3


def test_weights_of_an_implausible_version_do_not_stall_an_actor(tmp_path, session):
    cfg = small_config(tmp_path, batch_steps=64, minibatch_size=32)
    algorithm = get_algorithm("ppo")
    actor = Actor(cfg, algorithm, session, 0, 1)
    learner = LearnerLoop(cfg, algorithm, session, tmp_path)
    assert actor.wait_for_weights(timeout_s=EVENT_S)
    arrays = {k: v.numpy() for k, v in learner.updater.policy.state_dict().items()}
    stranger = reliable_publisher(session, learner.keys.weights)
    stranger.put(encode_weights(Weights(cfg.run_id, 2**62, 0, arrays)))
    assert until(lambda: actor.link.counts.ignored_weights == 1, between=actor.poll_learner)
    assert actor.version == 0
    # A plausible jump is adopted, but the learner keeps broadcasting its own version: the actor goes back.
    stranger.put(encode_weights(Weights(cfg.run_id, 500, 0, arrays)))
    assert until(lambda: actor.version == 500, between=actor.poll_learner)
    assert until(lambda: actor.version == learner.version, between=lambda: heartbeats(learner, actor))
    chunk = actor.run_chunk()
    learner.poll_until_handled(0, chunk.seq, timeout_s=EVENT_S)
    assert not learner.admission.rejections()  # its chunks are the learner's version again, not "future_version"


def test_a_chunk_far_ahead_of_an_actors_seq_is_refused_and_a_nearer_one_stalls_it_only_briefly(tmp_path, session):
    cfg = small_config(tmp_path, batch_steps=64, minibatch_size=32)
    algorithm = get_algorithm("ppo")
    actor = Actor(cfg, algorithm, session, 0, 1)
    learner = LearnerLoop(cfg, algorithm, session, tmp_path)
    assert actor.wait_for_credit(timeout_s=EVENT_S)
    learner.poll_until_handled(0, actor.run_chunk().seq, timeout_s=EVENT_S)
    stranger = reliable_publisher(session, learner.keys.traj(0))
    stranger.put(encode_chunk(chunk_for(cfg, seq=2**62)))
    assert until(lambda: learner.admission.rejections() == {"seq_jump": 1}, between=learner.poll)
    # Within the jump the learner allows: taken, and actor 0's own next chunks look like replays ...
    stranger.put(encode_chunk(chunk_for(cfg, seq=50)))
    learner.poll_until_handled(0, 50, timeout_s=EVENT_S)
    # ... until the actor, told by every Progress that the learner has seq 50 of it, numbers on after it.
    assert train_until(actor, learner, lambda: learner.credit.received[0] > 50, timeout_s=EVENT_S)
    assert actor.link.counts.renumbered == 1 and learner.admission.rejections().get("duplicate_seq", 0) >= 1


# --- 13: a RunConfig from a stranger ---------------------------------------------------------------

def config_payload(config_text: str, run_id: str = RUN) -> bytes:
    return msgpack.packb({"schema": SCHEMA_VERSION, "kind": "config", "run_id": run_id, "config": config_text})


@pytest.mark.parametrize("config, reason", [
    ({"algo": "ppo", "envs_per_actor": 1_000_000_000}, "out_of_range"),
    ({"algo": "ppo", "chunk_steps": 4096, "envs_per_actor": 4096}, "out_of_range"),
    ({"algo": "ppo", "actors": 5000}, "out_of_range"),
    ({"algo": "ppo", "hidden": "100000,100000"}, "out_of_range"),
    ({"algo": "ppo", "hidden": ",".join(["64"] * 50)}, "out_of_range"),
    ({"algo": "ppo", "envs_per_actor": "many"}, "bad_type"),
    ({"algo": "ppo", "envs_per_actor": 2.5}, "bad_type"),
    ({"algo": "ppo", "hidden": 64}, "bad_type"),
    ({"algo": "ppo", "run_id": "another-run"}, "wrong_run"),
])
def test_a_run_config_an_actor_cannot_afford_or_of_another_run_is_refused(config, reason):
    with pytest.raises(ProtocolError) as caught:
        decode_run_config(config_payload(json.dumps(config)), RUN, actor_limits())
    assert caught.value.reason == reason


@pytest.mark.parametrize("text", ["[" * 1000, "{\"a\": " * 100_000, "[" * 10_000 + "]" * 10_000])
def test_deeply_nested_config_json_is_a_protocol_error(text):
    with pytest.raises(ProtocolError):
        decode_run_config(config_payload(text), RUN, actor_limits())


@settings(max_examples=200, deadline=None)
@given(depth=st.integers(1, 5000), opener=st.sampled_from(["[", "{\"k\": ", "[{\"k\": "]), data=st.data())
def test_fuzz_nesting_inside_the_run_config_json(depth, opener, data):
    closer = {"[": "]", "{\"k\": ": "}", "[{\"k\": ": "}]"}[opener]
    text = opener * depth + data.draw(st.sampled_from(["1", "", "\"x\""])) + closer * data.draw(st.integers(0, depth))
    try:
        decode_run_config(config_payload(text), RUN, actor_limits())
    except ProtocolError:
        pass


def test_a_run_config_with_a_wrong_type_fails_validation_in_one_line():
    from zenrl.algos import ConfigError
    from zenrl.launch.options import config_from_dict
    config = decode_run_config(encode_run_config(RunConfig(RUN, {"algo": "ppo", "gamma": "high", "run_id": RUN})),
                               RUN, actor_limits()).config
    with pytest.raises(ConfigError, match="--gamma must be a number, got 'high'"):
        config_from_dict(config).validate()
    good = get_algorithm("ppo").config(run_id=RUN).to_dict()
    assert decode_run_config(encode_run_config(RunConfig(RUN, good)), RUN, actor_limits()).config == good


# --- 14: no live actors ----------------------------------------------------------------------------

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


@pytest.mark.slow
def test_an_actor_ignores_a_stop_while_the_learner_goes_on_and_obeys_one_when_it_goes_quiet(tmp_path, session):
    cfg = small_config(tmp_path)
    algorithm = get_algorithm("ppo")
    actor = Actor(cfg, algorithm, session, 0, 1)
    learner = LearnerLoop(cfg, algorithm, session, tmp_path)
    assert actor.wait_for_credit(timeout_s=EVENT_S)
    reliable_publisher(session, learner.keys.control).put(encode_stop(Stop(cfg.run_id, "done")))  # a stranger's
    pump(lambda: heartbeats(learner, actor), 2.5)
    assert not actor.stopped and actor.has_credit() and actor.link.counts.ignored_stops == 1
    learner.stop_actors()  # the learner's own, after which it sends nothing more
    assert until(lambda: actor.stopped, timeout_s=EVENT_S, between=actor.poll_learner)
    assert actor.link.counts.ignored_stops == 1


# --- 15: open episodes -----------------------------------------------------------------------------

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


# --- 16: metrics from anyone -----------------------------------------------------------------------

def metrics_payload(**fields) -> bytes:
    message = {"schema": SCHEMA_VERSION, "kind": "metrics", "run_id": RUN, "role": "actor", "source_id": "0",
               "host": "h", "pid": 1, "timestamp": 0.0, "values": {"x": 1.0}}
    return msgpack.packb({**message, **fields})


@pytest.mark.parametrize("fields, reason", [
    ({"host": "h" * 100_000}, "bad_value"),
    ({"role": "\x1b[2J\x1b[31mlearner"}, "bad_value"),
    ({"host": "evil\u202e"}, "bad_value"),  # a bidirectional override
    ({"source_id": "0\n1"}, "bad_value"),
    ({"values": {"x" * 1000: 1.0}}, "bad_value"),
    ({"values": {"x": float("nan")}}, "not_finite"),
    ({"values": {"x": float("inf")}}, "not_finite"),
    ({"timestamp": float("nan")}, "bad_value"),
])
def test_metrics_labels_are_short_and_printable_and_values_finite(fields, reason):
    with pytest.raises(ProtocolError) as caught:
        decode_metrics(metrics_payload(**fields), RUN)
    assert caught.value.reason == reason


def test_the_learners_own_metrics_decode(tmp_path, session):
    cfg = small_config(tmp_path)
    learner = LearnerLoop(cfg, get_algorithm("ppo"), session, tmp_path)
    learner.stats.last_update_metrics = {"loss_policy": float("nan")}  # as when every gradient step was skipped
    values = decode_metrics(encode_metrics(Metrics(cfg.run_id, "learner", "0", "host", 1, 0.0,
                                                   learner.live_values()))).values
    assert "loss_policy" not in values and values["skipped_updates"] == 0


def test_watch_prints_no_escape_sequences_and_run_ids_refuse_a_trailing_newline():
    line = live_line(Metrics(RUN, "actor", "0\x1b]0;pwned\x07", "\x1b[2Jhost", 1, 0.0, {"episodes": 3.0}))
    assert "\x1b" not in line and "\x07" not in line and "episodes 3" in line
    assert "\x1b" not in live_line(Metrics(RUN, "\x1b[31mlearner", "0", "h", 1, 0.0, {"\x1b[1mloss_x": 1.0}))
    with pytest.raises(ValueError):
        check_run_id("run\n")
    assert check_run_id("run") == "run"


# --- 17: a flood on one key ------------------------------------------------------------------------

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


# --- the decoder under a run's own limits -----------------------------------------------------------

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


def test_liveliness_tokens_under_names_no_actor_has_are_refused_and_counted(tmp_path, session, capsys):
    """A stranger's tokens on alive/actor/<name> neither reach the terminal nor count as actors, so the
    roster stays bounded by the actor ids and the "no live actors" end still comes."""
    cfg = small_config(tmp_path, progress_every=0.001)
    learner = LearnerLoop(cfg, get_algorithm("ppo"), session, tmp_path)
    bad = ["\x1b[2J\x1b[31mPWNED\x1b[0m", "A" * 3000, "1024", "007", "-1", "\u0661"]  # \u0661: an Arabic-Indic 1
    tokens = [session.liveliness().declare_token(learner.keys.alive("actor", name)) for name in [*bad, "5"]]
    assert until(lambda: learner.roster.actors_alive == {"5"} and learner.roster.bad_tokens == len(bad))
    learner.poll(max_wait_s=0.01)
    line = capsys.readouterr().out
    assert "| actors 1\n" in line and "PWNED" not in line and "\x1b" not in line
    assert learner.roster.silent_actors(after_s=0) == ["5"]
    assert learner.rejections()["bad_token"] == len(bad) and learner.live_values()["rejected_bad_token"] == len(bad)
    for token in tokens:
        token.undeclare()
    assert until(lambda: not learner.roster.actors_alive)


# --- watchers believe no claimed identity -----------------------------------------------------------

def _metrics_payload(role: str, source_id: str, values: dict) -> bytes:
    return encode_metrics(Metrics(RUN, role, source_id, "host", 1, time.time(), values))


def test_a_metrics_message_on_another_roles_key_is_refused_by_watchers(session, capsys):
    from zenrl.launch.watch import metrics_messages
    keys = keys_for(RUN)
    forged = reliable_publisher(session, keys.metrics("actor", "7"))
    genuine = reliable_publisher(session, keys.metrics("learner", "0"))
    done = threading.Event()

    def publish():
        while not done.is_set():  # until the watcher has read five
            forged.put(_metrics_payload("learner", "0", {"env_steps": 999_999_999}))
            genuine.put(_metrics_payload("learner", "0", {"env_steps": 100}))
            time.sleep(0.02)

    thread = threading.Thread(target=publish)
    thread.start()
    received = []
    try:
        for message in metrics_messages(session, RUN, duration_s=EVENT_S):
            received.append(message)
            if len(received) == 5:
                break
    finally:
        done.set()
        thread.join()
    assert received and {m.values["env_steps"] for m in received} == {100}
    assert capsys.readouterr().err.count("wrong_key") == 1  # said once, not once per message


def test_record_writes_no_cell_a_spreadsheet_would_run_as_a_formula(tmp_path):
    from zenrl.launch.watch import record
    endpoint = free_endpoint()
    out = tmp_path / "record.csv"
    with open_session(listen=[endpoint]) as session:
        publisher = reliable_publisher(session, keys_for(RUN).metrics("actor", "0"))
        thread = threading.Thread(target=record, args=(endpoint, RUN, out, 2.0))
        thread.start()
        while thread.is_alive():
            publisher.put(_metrics_payload("actor", "0", {'=HYPERLINK("http://x")': 1.0, "+1": -2.0, "ok": -3.0}))
            time.sleep(0.05)
    rows = list(csv.DictReader(out.open()))
    assert rows and {r["name"] for r in rows} == {'\'=HYPERLINK("http://x")', "'+1", "ok"}
    assert {float(r["value"]) for r in rows} == {1.0, -2.0, -3.0}  # numbers stay numbers, minus signs and all


# --- metrics beyond what the run can produce -------------------------------------------------------

def stranger_metrics(role: str, values: dict, row: str = "") -> bytes:
    return encode_metrics(Metrics(RUN, role, "0", "stranger", 1, time.time(), values, *([row] if row else [])))


def test_metrics_beyond_what_the_run_can_produce_are_refused_and_counted_and_end_no_sink(tmp_path, session,
                                                                                          capsys):
    from zenrl.launch.signals import StopRequested
    from zenrl.launch.sinks import MetricsFeed, Sink
    from zenrl.launch.tensorboard import TensorBoardSink
    from zenrl.protocol.metrics_limits import metrics_limits
    from zenrl.protocol.session import metrics_publisher

    class Kept(Sink):
        def __init__(self):
            self.records = []

        def record(self, record):
            self.records.append(record)

    class Breaks(Sink):
        name = "a sink that breaks"

        def record(self, record):
            raise ValueError("broken")

    cfg = small_config(tmp_path, steps=10_000)  # chunks of 4 x 8 steps: env steps end below 2 x (10,000 + 32)
    kept, board = Kept(), tmp_path / "board"
    feed = MetricsFeed([kept, Breaks(), TensorBoardSink(board)], limits=metrics_limits(cfg.to_dict()))
    feed.attach(session, RUN)
    learner, actor = (metrics_publisher(session, keys_for(RUN).metrics(role, "0")) for role in ("learner", "actor"))
    beyond = [{"env_steps": 1e300}, {"env_steps": 20_065}, {"env_steps": -1}, {"env_steps": 10.5},
              {"episodes": 1e18}, {"updates": 2.0**60}, {"actors_alive": 5000}, {"steps_per_s": 1e300},
              {"wall_s": -3}, {"loss_policy": 1e39}]
    actor.put(stranger_metrics("actor", {"env_steps": 64, "episode_return": -500}, row="episode"))  # the learner's only
    for values in beyond:
        learner.put(stranger_metrics("learner", values))
    learner.put(stranger_metrics("learner", {"env_steps": 20_064, "loss_policy": 3e38}))  # the bounds themselves
    learner.put(stranger_metrics("learner", {"env_steps": 512, "episode_return": -500}, row="episode"))
    stop = StopRequested()
    try:
        assert until(lambda: len(kept.records) == 2 and sum(feed.reader.refused.values()) == len(beyond) + 1,
                     between=lambda: feed.poll(stop)), \
            f"got {len(kept.records)} records and {dict(feed.reader.refused)} refused"
        assert not stop  # the sink that raised on both records ended nothing
        feed.close({"env_steps": 512})
    finally:
        stop.restore()
    assert feed.reader.refused == {"out_of_range": len(beyond), "bad_value": 1}
    assert feed.sink_errors == {"a sink that breaks": 2} and feed.error is None
    assert [(r.kind, r.env_steps) for r in kept.records] == [("live", 20_064), ("episode", 512)]
    err = capsys.readouterr().err
    assert err.count("a sink that breaks failed on a metrics record") == 1  # said once; then counted
    assert "refused 11 metrics message(s) the run cannot have sent (bad_value 1, out_of_range 10)" in err
    events = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator").EventAccumulator(str(board))
    events.Reload()
    assert [e.step for e in events.Scalars("learner/env_steps")] == [20_064]
    assert [e.step for e in events.Scalars("episode/episode_return")] == [512]


@pytest.mark.slow
def test_a_strangers_metrics_end_neither_a_tensorboard_run_nor_its_record(tmp_path):
    import signal

    from zenrl.protocol.session import metrics_publisher, open_client
    run_dir, board, recorded = tmp_path / "run", tmp_path / "board", tmp_path / "recorded"
    flags = ["--algo", "ppo", "--steps", "60000", "--run-id", RUN, "--envs-per-actor", "8", "--eval-episodes", "1",
             "--progress-every", "0", "--tensorboard", str(board)]
    with training_and_its_record(run_dir, recorded, flags) as (training, record):
        endpoint = (run_dir / "endpoint.txt").read_text().strip()
        with open_client([endpoint], wait_s=30) as stranger:
            learner_key = metrics_publisher(stranger, keys_for(RUN).metrics("learner", "0"))
            while training.poll() is None:  # the learner's key, the learner's role: only the values give it away
                learner_key.put(stranger_metrics("learner", {"env_steps": 1e300, "steps_per_s": 1e300}))
                time.sleep(0.05)
        _, err = training.communicate(timeout=240)
        record.send_signal(signal.SIGINT)
        _, record_err = record.communicate(timeout=60)
    assert training.returncode == 0, err
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["stopped_by"] is None and summary["env_steps"] >= 60_000
    for said in (err, record_err):  # refused where the metrics enter, counted, and said in one line each
        assert "ignoring a bad metrics message (out_of_range: env_steps 1e+300" in said and "Traceback" not in said
        assert "metrics message(s) the run cannot have sent (out_of_range " in said
    accumulator = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")
    for logdir in (board / "run", recorded / "run"):
        events = accumulator.EventAccumulator(str(logdir))
        events.Reload()
        assert max(e.step for e in events.Scalars("learner/env_steps")) == summary["env_steps"]


def test_a_metrics_row_says_its_kind_and_no_other_kind_decodes():
    row = decode_metrics(stranger_metrics("learner", {"env_steps": 64, "loss_policy": 0.5}, row="update"), RUN)
    assert row.row == "update" and row.values == {"env_steps": 64.0, "loss_policy": 0.5}
    assert decode_metrics(stranger_metrics("learner", {"env_steps": 64}), RUN).row == ""  # live metrics
    message = msgpack.unpackb(stranger_metrics("learner", {"env_steps": 64}, row="eval"))
    for bogus in ("live", "Episode", 3, ["update"], None):
        with pytest.raises(ProtocolError) as caught:
            decode_metrics(msgpack.packb({**message, "row": bogus}), RUN)
        assert caught.value.reason == "bad_value"


def test_an_actors_first_report_before_it_holds_weights_is_within_the_runs_bounds(tmp_path):
    """An actor reports as soon as it starts, with policy_version -1 until its first weights: the bounds
    where metrics enter take it (a notebook's bar once refused it and said so in the cell's last line)."""
    from zenrl.actors.actor import ActorMetrics
    from zenrl.actors.link import LinkCounts
    from zenrl.protocol.metrics_limits import check_metrics, metrics_limits

    class Keep:
        def put(self, payload):
            self.payload = payload
    publisher = Keep()
    ActorMetrics(publisher, RUN, 0).maybe_put(-1, LinkCounts())
    message = decode_metrics(publisher.payload, RUN)
    assert message.values["policy_version"] == -1
    assert check_metrics(message, metrics_limits(small_config(tmp_path).to_dict())) is message
    with pytest.raises(ProtocolError, match="policy_version"):
        check_metrics(message._replace(values={**message.values, "policy_version": -2.0}), metrics_limits(None))
