"""A training run under attack: hostile messages on its trajectory keys, from another Zenoh session,
while it trains in processes mode. The learner refuses each one, counts it by reason, keeps its
memory bounded, and the run still solves."""
from __future__ import annotations

import json
import subprocess
import sys
import time

import msgpack
import numpy as np

from zenrl.protocol import decode_progress, encode_chunk, keys_for
from zenrl.protocol.session import open_session, reliable_publisher
from tests.helpers import free_endpoint, make_chunk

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
    ]
    i = 0
    while True:
        reason, make = kinds[i % len(kinds)]
        yield reason, make(i)
        i += 1


def test_hostile_messages_are_refused_counted_and_the_run_still_solves(tmp_path):
    endpoint = free_endpoint()
    run_dir = tmp_path / "run"
    # A whole 400k-step budget rather than --stop-when-solved: the policy that first brings the training
    # mean to -100 can evaluate greedily worse than -100 (one CI run: -110), a trained one does not.
    training = subprocess.Popen(
        [sys.executable, "-m", "zenrl", "train", "--algo", "ppo", "--mode", "processes", "--seed", "0",
         "--steps", "400000", "--run-id", RUN, "--listen", endpoint,
         "--progress-every", "0", "--run-dir", str(run_dir)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    keys = keys_for(RUN)
    sent: dict[str, int] = {}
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
            rng = np.random.default_rng(0)
            for n, (reason, payload) in enumerate(hostile_payloads(consumed, rng)):
                if n == HOSTILE_MESSAGES or training.poll() is not None:
                    break
                publishers[n % len(publishers)].put(payload)
                sent[reason] = sent.get(reason, 0) + 1
                if n % 100 == 0:
                    time.sleep(0.005)  # spread the attack over the run rather than one burst
        out, _ = training.communicate(timeout=240)
    finally:
        if training.poll() is None:
            training.kill()
    assert sum(sent.values()) == HOSTILE_MESSAGES, f"the run ended after {sum(sent.values())} messages: {out}"
    assert training.returncode == 0, out
    summary = json.loads((run_dir / "summary.json").read_text())
    print(json.dumps({k: summary[k] for k in ("rejected", "queue_dropped", "peak_rss_mb", "solved_wall_s", "eval_mean")}))
    rejected = summary["rejected"]
    for reason in sent:
        assert rejected.get(reason, 0) > 0, (reason, rejected)
    # Every hostile message was refused, or dropped unread when the inbox was full (counted too).
    assert sum(rejected.values()) + summary["queue_dropped"] >= HOSTILE_MESSAGES, summary
    assert summary["solved"], summary
    assert summary["eval_mean"] >= -100, summary
    # A learner process with torch is ~400 MB here; 10,000 messages of up to 2 MB did not pile up.
    assert summary["peak_rss_mb"] < 900, summary
