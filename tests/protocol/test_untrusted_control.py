"""Progress and liveliness tokens from a stranger: a Progress beyond what chunks may carry is refused, one
that claims more of an actor's chunks than it sent is ignored and counted, and liveliness tokens under
names no actor has are refused and counted."""
from __future__ import annotations

import msgpack
import pytest

from tests.helpers import EVENT_S, FakeClock, actor_and_learner, small_config, until
from tests.protocol.test_untrusted_chunks import RUN
from zenrl.algos import get_algorithm
from zenrl.learner.learner import LearnerLoop
from zenrl.protocol import SCHEMA_VERSION, Progress, ProtocolError, decode_progress, encode_progress
from zenrl.protocol.session import reliable_publisher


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
    cfg, actor, learner = actor_and_learner(tmp_path, session, batch_steps=64, minibatch_size=32)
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


def test_liveliness_tokens_under_names_no_actor_has_are_refused_and_counted(tmp_path, session, capsys):
    """A stranger's tokens on alive/actor/<name> neither reach the terminal nor count as actors, so the
    roster stays bounded by the actor ids and the "no live actors" end still comes."""
    cfg = small_config(tmp_path, progress_every=0.001)
    clock = FakeClock()
    learner = LearnerLoop(cfg, get_algorithm("ppo"), session, tmp_path, clock=clock)
    bad = ["\x1b[2J\x1b[31mPWNED\x1b[0m", "A" * 3000, "1024", "007", "-1", "\u0661"]  # \u0661: an Arabic-Indic 1
    tokens = [session.liveliness().declare_token(learner.keys.alive("actor", name)) for name in [*bad, "5"]]
    assert until(lambda: learner.roster.actors_alive == {"5"} and learner.roster.bad_tokens == len(bad))
    clock.advance(1.0)  # a progress line is due, and actor 5 has sent nothing since the run began
    learner.poll()
    line = capsys.readouterr().out
    assert "| actors 1\n" in line and "PWNED" not in line and "\x1b" not in line
    assert learner.roster.silent_actors(after_s=0) == ["5"]
    assert learner.rejections()["bad_token"] == len(bad) and learner.live_values()["rejected_bad_token"] == len(bad)
    for token in tokens:
        token.undeclare()
    assert until(lambda: not learner.roster.actors_alive)
