"""Two runs never share a learner: a processes-mode run whose chosen port another run bound first moves
its learner to a free one (its actors follow), a taken --listen is refused, and a second learner of a
run id on one Zenoh network refuses to start, even when both start at once."""
from __future__ import annotations

import time

import pytest

from tests.helpers import EVENT_S, free_endpoint
from zenrl.launch import learner_hub
from zenrl.launch.errors import TrainingError
from zenrl.protocol.session import open_hub, open_session


def test_the_learner_leaves_a_chosen_port_another_learner_holds_and_keeps_one_asked_for():
    taken = free_endpoint()
    with open_hub([taken]):
        session, endpoint = learner_hub.open_learner_hub(taken, "", "", may_move=True)
        with session:
            assert endpoint != taken and endpoint.startswith("tcp/127.0.0.1:")
        with pytest.raises(TrainingError, match=f"--listen {taken}: in use"):
            learner_hub.open_learner_hub(taken, "", "", may_move=False)


def test_a_learner_whose_router_is_not_up_goes_on_with_a_warning(monkeypatch, capsys):
    monkeypatch.setattr(learner_hub, "LINK_WAIT_S", 0.5)
    nowhere = free_endpoint()
    with open_session(connect=[nowhere], mode="router") as session:
        started = time.monotonic()
        token = learner_hub.claim_run_id(session, "alone", nowhere)
        assert time.monotonic() - started < EVENT_S  # it went on, and the warning says after how long
        token.undeclare()
    assert f"warning: {nowhere} not reached within 0.5 s" in capsys.readouterr().err
