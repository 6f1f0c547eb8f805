"""A training run under attack: hostile messages on its trajectory keys, from another Zenoh session,
while it trains in processes mode. The learner refuses each one, counts it by reason, keeps its
memory bounded, and the run still solves. The same stranger also publishes well-formed poison on
the actors' keys (weights that overflow or claim version 2**62, forged Progress, Stop): the actors
refuse or ignore each, and count it in their metrics."""
from __future__ import annotations

import json
import subprocess
import sys
import time

import msgpack
import numpy as np
import pytest

from tests.helpers import free_endpoint, make_chunk
from zenrl.protocol import (
    Progress,
    RunConfig,
    Stop,
    decode_metrics,
    decode_progress,
    decode_weights,
    encode_chunk,
    encode_progress,
    encode_run_config,
    encode_stop,
    encode_weights,
    keys_for,
)
from zenrl.protocol.session import open_session, reliable_publisher

RUN = "hostile"
HOSTILE_MESSAGES = 10_500


def hostile_payloads(consumed_seq: int, rng: np.random.Generator):
    """One hostile payload after another, cycling through every kind of attack; yields (reason, bytes).
    ``consumed_seq``: a sequence number of actor 0 the learner has already taken."""
    template = make_chunk(steps=32, envs=32, run_id=RUN, actor_id=0, seq=0, policy_version=0,
                          truncate_at=None, terminate_at=None, episode_returns=np.zeros(0, np.float32),
                          episode_lengths=np.zeros(0, np.int64))
    valid = encode_chunk(template)
    steps, envs = template.actions.shape

    def repack(**fields) -> bytes:
        message = msgpack.unpackb(valid, raw=False)
        message.update(fields)
        return msgpack.packb(message, use_bin_type=True)

    def with_array(name, array) -> bytes:
        return encode_chunk(template._replace(**{name: array}))

    obs64 = template.observations.astype(np.float64)
    kinds = [
        ("malformed", lambda i: rng.bytes(int(rng.integers(1, 200)))),
        ("malformed", lambda i: valid[:int(rng.integers(1, len(valid) - 1))]),  # truncated
        ("schema", lambda i: repack(schema=99)),
        ("wrong_run", lambda i: repack(run_id="someone-else")),
        ("bad_shape", lambda i: with_array("observations", template.observations[:, :, :5])),
        ("bad_dtype", lambda i: repack(observations={"dtype": "<f8", "shape": list(obs64.shape),
                                                     "data": obs64.tobytes()})),
        ("not_finite", lambda i: with_array("rewards", np.full((steps, envs), np.nan, np.float32))),
        ("not_finite", lambda i: with_array("rewards", np.full((steps, envs), -np.inf, np.float32))),
        ("bad_action", lambda i: with_array("actions", np.full((steps, envs), 3))),
        ("bad_action", lambda i: with_array("actions", np.full((steps, envs), -1))),
        ("too_large", lambda i: rng.bytes(2 * 1024 * 1024) if i % 50 == 0 else
            repack(actions={"dtype": "<i8", "shape": [steps, 4096], "data": b"\0" * 8 * steps * 4096})),
        ("duplicate_seq", lambda i: encode_chunk(template._replace(seq=i % (consumed_seq + 1)))),  # a replay
        ("future_version", lambda i: encode_chunk(template._replace(actor_id=0, seq=10**9 + i, policy_version=10**6))),
        # Well formed, but not what this run can produce (issue 14, part B):
        ("implausible_logp", lambda i: with_array("behaviour_logp", np.full((steps, envs), -100.0, np.float32))),
        ("obs_out_of_space", lambda i: with_array("observations", np.full_like(template.observations, 1e30))),
        ("wrong_length", lambda i: encode_chunk(make_chunk(steps=1, envs=envs, run_id=RUN, actor_id=0, seq=0,
                                                           policy_version=0, truncate_at=None, terminate_at=None))),
        ("bad_episodes", lambda i: encode_chunk(template._replace(  # 100 "finished" episodes, no done step
            episode_returns=np.zeros(100, np.float32), episode_lengths=np.full(100, 2**62, np.int64)))),
        ("bad_episodes", lambda i: encode_chunk(make_chunk(  # one termination, lasting 2**62 steps
            steps=steps, envs=envs, run_id=RUN, actor_id=0, seq=0, policy_version=0, truncate_at=None,
            episode_returns=np.zeros(1, np.float32), episode_lengths=np.full(1, 2**62, np.int64)))),
        ("seq_jump", lambda i: encode_chunk(template._replace(seq=2**62))),  # actor 0's chunks would be replays
    ]  # 19 kinds: not a multiple of the 3 publishers, so every kind reaches actor 0's own key too
    i = 0
    while True:
        reason, make = kinds[i % len(kinds)]
        yield reason, make(i)
        i += 1


def poison_for_actors(session, keys) -> list:
    """(publisher, payload) pairs of well-formed messages for the actors' keys, made from the learner's
    own weights: overflowing rows, an implausible version, forged Progress, a Stop and a huge config."""
    weights = session.declare_subscriber(keys.weights)
    deadline = time.monotonic() + 30
    while (sample := weights.try_recv()) is None:
        assert time.monotonic() < deadline, "no weights from the learner"
        time.sleep(0.01)
    weights.undeclare()
    real = decode_weights(sample.payload.to_bytes(), RUN, None)
    overflowing = {k: v.copy() for k, v in real.arrays.items()}
    overflowing["logits_net.4.weight"][::2], overflowing["logits_net.4.weight"][1::2] = 3e38, -3e38
    publish = {key: reliable_publisher(session, key) for key in (keys.weights, keys.progress, keys.control,
                                                                 keys.config)}
    return [
        (publish[keys.weights], encode_weights(real._replace(version=real.version + 500, arrays=overflowing))),
        (publish[keys.weights], encode_weights(real._replace(version=2**62))),
        (publish[keys.progress], encode_progress(Progress(RUN, 0, 0, {0: 2**61}, {0: 2**61}))),
        (publish[keys.progress], encode_progress(Progress(RUN, 0, 0, {0: 2**64 - 1}, {}))),
        (publish[keys.control], encode_stop(Stop(RUN, "done"))),
        (publish[keys.config], encode_run_config(RunConfig(RUN, {"algo": "ppo", "envs_per_actor": 10**9}))),
    ]


ACTOR_COUNTERS = ("rejected_weights", "ignored_weights", "ignored_progress", "ignored_stops")


def actor_metrics_seen(subscriber, seen: dict[str, float]) -> None:
    """Fold the actor's metrics messages received since into ``seen``: the highest value of each."""
    while (sample := subscriber.try_recv()) is not None:
        for name, value in decode_metrics(sample.payload.to_bytes()).values.items():
            seen[name] = max(seen.get(name, value), value)


@pytest.mark.slow
def test_hostile_messages_are_refused_counted_and_the_run_still_solves(tmp_path):
    endpoint = free_endpoint()
    run_dir = tmp_path / "run"
    # A whole 250k-step budget rather than --stop-when-solved: the policy that first brings the training
    # mean to -100 can evaluate greedily worse than -100 (one CI run: -110), a trained one does not.
    training = subprocess.Popen(
        [sys.executable, "-m", "zenrl", "train", "--algo", "ppo", "--mode", "processes", "--seed", "0",
         "--steps", "250000", "--run-id", RUN, "--listen", endpoint,
         "--progress-every", "0", "--run-dir", str(run_dir)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    keys = keys_for(RUN)
    sent: dict[str, int] = {}
    sent_rogue = 0
    try:
        with open_session(connect=[endpoint]) as attacker:
            progress = attacker.declare_subscriber(keys.progress)
            consumed = -1
            deadline = time.monotonic() + 60
            while consumed < 3 and time.monotonic() < deadline:  # training is under way
                sample = progress.try_recv()
                if sample is None:
                    time.sleep(0.01)
                else:
                    consumed = decode_progress(sample.payload.to_bytes(), RUN).consumed.get(0, -1)
            assert consumed >= 3, "the learner never took a chunk from actor 0"
            publishers = [reliable_publisher(attacker, keys.traj(a)) for a in (0, 1, 999)]
            rogue = reliable_publisher(attacker, keys.prefix + "/traj/rogue")  # a key no actor publishes on
            actor_poison = poison_for_actors(attacker, keys)
            actor_counts = attacker.declare_subscriber(keys.metrics("actor", "0"))
            rng = np.random.default_rng(0)
            for n, (reason, payload) in enumerate(hostile_payloads(consumed, rng)):
                if n == HOSTILE_MESSAGES or training.poll() is not None:
                    break
                publishers[n % len(publishers)].put(payload)
                sent[reason] = sent.get(reason, 0) + 1
                if n % 10 == 0:
                    rogue.put(payload)
                    sent_rogue += reason != "too_large"  # a payload too large is refused before its key is read
                if n % 100 == 0:
                    time.sleep(0.005)  # spread the attack over the run rather than one burst
                if n % 500 == 0:  # one at a time: an actor keeps only the newest weights message
                    key, message = actor_poison[n // 500 % len(actor_poison)]
                    key.put(message)
            seen: dict[str, float] = {}
            deadline = time.monotonic() + 10  # the actor's metrics come every second
            while time.monotonic() < deadline and not all(seen.get(c, 0) > 0 for c in ACTOR_COUNTERS):
                actor_metrics_seen(actor_counts, seen)
                time.sleep(0.1)
        out, _ = training.communicate(timeout=240)
    finally:
        if training.poll() is None:
            training.kill()
    assert sum(sent.values()) == HOSTILE_MESSAGES, f"the run ended after {sum(sent.values())} messages: {out}"
    assert training.returncode == 0, out
    summary = json.loads((run_dir / "summary.json").read_text())
    print(json.dumps({k: summary[k] for k in ("rejected", "queue_dropped", "peak_rss_mb", "solved_wall_s",
                                              "eval_mean")}))
    rejected = summary["rejected"]
    for reason in sent:
        assert rejected.get(reason, 0) > 0, (reason, rejected)
    assert rejected.get("wrong_key", 0) > 0 and rejected.get("bad_key", 0) == sent_rogue, rejected
    # Every hostile message was refused, or dropped unread when the inbox was full (counted too).
    assert sum(rejected.values()) + summary["queue_dropped"] >= HOSTILE_MESSAGES, summary
    # The actor refused or ignored each message on its own keys, and said so in its metrics.
    print(json.dumps({counter: seen.get(counter) for counter in ACTOR_COUNTERS}))
    for counter in ACTOR_COUNTERS:
        assert seen.get(counter, 0) > 0, (counter, seen)
    assert summary["solved"], summary
    assert summary["eval_mean"] >= -100, summary
    # A learner process with torch is ~400 MB here; 10,000 messages of up to 2 MB did not pile up.
    assert summary["peak_rss_mb"] < 900, summary
