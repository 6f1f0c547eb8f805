"""A Stop from a stranger: an actor ignores it while its learner's heartbeats go on, and obeys the
learner's own once the learner goes quiet."""
from __future__ import annotations

import pytest

from tests.helpers import EVENT_S, actor_and_learner, heartbeats, until
from zenrl.protocol import Stop, encode_stop
from zenrl.protocol.session import reliable_publisher


def pump(step, seconds: float) -> None:
    """Call ``step`` for ``seconds``: in-session deliveries take well under a millisecond."""
    until(lambda: False, timeout_s=seconds, between=step)


@pytest.mark.slow
def test_an_actor_ignores_a_stop_while_the_learner_goes_on_and_obeys_one_when_it_goes_quiet(tmp_path, session):
    cfg, actor, learner = actor_and_learner(tmp_path, session)
    assert actor.wait_for_credit(timeout_s=EVENT_S)
    reliable_publisher(session, learner.keys.control).put(encode_stop(Stop(cfg.run_id, "done")))  # a stranger's
    pump(lambda: heartbeats(learner, actor), 2.5)
    assert not actor.stopped and actor.has_credit() and actor.link.counts.ignored_stops == 1
    learner.stop_actors()  # the learner's own, after which it sends nothing more
    assert until(lambda: actor.stopped, timeout_s=EVENT_S, between=actor.poll_learner)
    assert actor.link.counts.ignored_stops == 1
