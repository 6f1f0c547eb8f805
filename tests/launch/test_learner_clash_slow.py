"""Two runs never share a learner: a processes-mode run whose chosen port another run bound first moves
its learner to a free one (its actors follow), a taken --listen is refused, and a second learner of a
run id on one Zenoh network refuses to start, even when both start at once."""
from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest

from tests.helpers import free_endpoint, race
from zenrl.algos import get_algorithm
from zenrl.cli.commands import main
from zenrl.launch import learner_hub
from zenrl.launch import supervisor as supervisor_module
from zenrl.launch.errors import TrainingError
from zenrl.launch.train import train
from zenrl.protocol.session import open_hub, open_session


class OtherRun:
    """A hub on ``endpoint``, as another run's learner would have, that notes every key published or
    declared alive on it."""

    def __init__(self, endpoint: str):
        self.session = open_hub([endpoint])
        self.keys: set[str] = set()
        self.subscriber = self.session.declare_subscriber("zenrl/**", lambda s: self.keys.add(str(s.key_expr)))
        self.alive = self.session.liveliness().declare_subscriber(
            "zenrl/**", lambda s: self.keys.add(str(s.key_expr)), history=True)

    def saw(self, run_id: str) -> list[str]:
        return sorted(key for key in self.keys if key.startswith(f"zenrl/{run_id}/"))

    def close(self) -> None:
        self.session.close()


def tiny_processes_config(tmp_path, run_id: str, **overrides):
    return get_algorithm("ppo").config(mode="processes", steps=4096, eval_episodes=1, progress_every=0,
                                       run_id=run_id, run_dir=str(tmp_path / run_id), **overrides)


@pytest.mark.slow
def test_a_run_whose_chosen_port_was_bound_meanwhile_moves_its_learner_and_never_joins_the_other(tmp_path,
                                                                                                 monkeypatch):
    """Two runs started in the same second both find the port free; the first learner binds it."""
    taken = free_endpoint()
    other = OtherRun(taken)
    try:
        monkeypatch.setattr(supervisor_module, "choose_listen", lambda requested: taken)
        summary = train(tiny_processes_config(tmp_path, "second"))
        time.sleep(0.5)  # anything the second run sent the other's hub has arrived
        assert other.saw("second") == []
    finally:
        other.close()
    assert summary["env_steps"] >= 4096 and set(summary["actors_seen"]) == {"0"}
    endpoint = (tmp_path / "second" / "endpoint.txt").read_text().strip()
    assert endpoint.startswith("tcp/127.0.0.1:") and endpoint != taken
    assert json.loads((tmp_path / "second" / "config.json").read_text())["listen"] == endpoint


@pytest.mark.slow
def test_a_listen_endpoint_that_is_taken_is_refused_in_one_line_and_no_actor_joins_it(tmp_path, capsys):
    taken = free_endpoint()
    other = OtherRun(taken)
    try:
        assert main(["train", "--algo", "ppo", "--steps", "4096", "--progress-every", "0", "--listen", taken,
                     "--run-id", "refused", "--run-dir", str(tmp_path / "run")]) == 2
        time.sleep(0.5)
        assert other.saw("refused") == []
    finally:
        other.close()
    err = capsys.readouterr().err
    assert f"--listen {taken}: another process listens on port" in err and "Traceback" not in err, err
    assert not (tmp_path / "run").exists()  # refused before the run directory was made


@pytest.mark.slow
def test_a_second_learner_of_a_run_id_on_the_same_router_refuses_to_start(tmp_path, capsys):
    router = free_endpoint()
    with open_hub([router]):
        first = subprocess.Popen([sys.executable, "-m", "zenrl", "learner", "--listen", free_endpoint(), "--connect",
                                  router, "--run-id", "shared", "--algo", "ppo", "--progress-every", "0",
                                  "--run-dir", str(tmp_path / "first")],
                                 stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        try:
            deadline = time.monotonic() + 120
            while not (tmp_path / "first" / "metrics.csv").exists():
                assert first.poll() is None and time.monotonic() < deadline, "the first learner did not start"
                time.sleep(0.1)
            started = time.monotonic()
            assert main(["learner", "--listen", free_endpoint(), "--connect", router, "--run-id", "shared",
                         "--algo", "ppo", "--progress-every", "0", "--run-dir", str(tmp_path / "second")]) == 2
            assert time.monotonic() - started < 10
            assert first.poll() is None  # the first one goes on
        finally:
            first.kill()
            first.wait(timeout=10)
    err = capsys.readouterr().err
    assert f"run shared has a learner already on the network of {router}" in err and "--run-id" in err, err
    assert not (tmp_path / "second").exists()  # refused before the run directory is touched


@pytest.mark.slow
def test_two_learners_claiming_one_run_id_at_once_never_both_go_on():
    router = free_endpoint()
    with open_hub([router]):
        for attempt in range(3):
            run_id = f"together{attempt}"
            sessions = [open_session(connect=[router], mode="router") for _ in range(2)]
            outcomes = race([lambda session=session: learner_hub.claim_run_id(session, run_id, router)
                             for session in sessions], TrainingError)
            assert len(outcomes) == 2
            assert sum(not isinstance(outcome, str) for outcome in outcomes) <= 1, outcomes
            # and a learner that comes later is refused by whichever went on, or both refused ones' absence
            with open_session(connect=[router], mode="router") as late:
                claimed = [outcome for outcome in outcomes if not isinstance(outcome, str)]
                if claimed:
                    with pytest.raises(TrainingError, match=f"run {run_id} has a learner already"):
                        learner_hub.claim_run_id(late, run_id, router)
                else:
                    learner_hub.claim_run_id(late, run_id, router).undeclare()
            for session in sessions:
                session.close()
