"""Weights from a stranger on the actors' key: finite weights whose outputs are not finite are refused and
counted, and a version no learner has made does not stall an actor, which goes back to its learner's."""
from __future__ import annotations

import numpy as np

from tests.helpers import EVENT_S, actor_and_learner, heartbeats, policy_arrays, until
from zenrl.launch.lockstep import poll_until_handled
from zenrl.protocol import Weights, encode_weights
from zenrl.protocol.session import reliable_publisher


def test_an_actor_refuses_finite_weights_that_give_non_finite_outputs(tmp_path, session):
    cfg, actor, learner = actor_and_learner(tmp_path, session)
    assert actor.wait_for_weights(timeout_s=EVENT_S)
    arrays = policy_arrays(learner)
    output = arrays["logits_net.4.weight"]  # logits of +-inf: act() then raised on NaN probabilities
    output[::2], output[1::2] = 3e38, -3e38
    reliable_publisher(session, learner.keys.weights).put(encode_weights(Weights(cfg.run_id, 1, 0, arrays)))
    assert until(lambda: actor.link.counts.rejected_weights == 1, between=actor.poll_learner)
    assert actor.version == 0
    chunk = actor.run_chunk()  # acts on with the weights it had
    assert np.isfinite(chunk.behaviour_logp).all()


def test_weights_of_an_implausible_version_do_not_stall_an_actor(tmp_path, session):
    cfg, actor, learner = actor_and_learner(tmp_path, session, batch_steps=64, minibatch_size=32)
    assert actor.wait_for_weights(timeout_s=EVENT_S)
    arrays = policy_arrays(learner)
    stranger = reliable_publisher(session, learner.keys.weights)
    stranger.put(encode_weights(Weights(cfg.run_id, 2**62, 0, arrays)))
    assert until(lambda: actor.link.counts.ignored_weights == 1, between=actor.poll_learner)
    assert actor.version == 0
    # A plausible jump is adopted, but the learner keeps broadcasting its own version: the actor goes back.
    stranger.put(encode_weights(Weights(cfg.run_id, 500, 0, arrays)))
    assert until(lambda: actor.version == 500, between=actor.poll_learner)
    assert until(lambda: actor.version == learner.version, between=lambda: heartbeats(learner, actor))
    chunk = actor.run_chunk()
    poll_until_handled(learner, 0, chunk.seq, timeout_s=EVENT_S)
    assert not learner.admission.rejections()  # its chunks are the learner's version again, not "future_version"
