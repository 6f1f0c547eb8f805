"""Separate roles on several machines: each connects with its own settings, and impossible ones are
refused at start."""
from __future__ import annotations

import json
import time

from tests.helpers import EVENT_S, free_endpoint, sessions_opened
from zenrl.algos import get_algorithm
from zenrl.cli.commands import main
from zenrl.launch.roles import public_config, repeats_stop


def credentials(path, dictionary) -> str:
    path.write_text(json.dumps({"transport": {"auth": {"usrpwd": {
        "user": "actor", "password": "correct-horse", "dictionary_file": str(dictionary)}}}}))
    return str(path)


def test_the_published_config_carries_no_connection_settings():
    cfg = get_algorithm("ppo").config(zenoh_config="/home/learner/secret.json5", listen="tcp/10.1.2.3:7447")
    published = public_config(cfg)
    assert published["zenoh_config"] == "" and published["listen"] == ""
    assert {k: v for k, v in published.items() if k not in ("zenoh_config", "listen")} == \
        {k: v for k, v in cfg.to_dict().items() if k not in ("zenoh_config", "listen")}


def test_only_a_learner_whose_actors_its_supervisor_stops_leaves_without_repeating_its_stop():
    seen = {"0": {}, "1": {}}
    assert repeats_stop(supervised=False, actors=2, actors_seen=seen)  # zenrl learner: actors elsewhere
    assert not repeats_stop(supervised=True, actors=2, actors_seen=seen)  # zenrl train: its children only
    assert not repeats_stop(supervised=True, actors=2, actors_seen={})
    assert repeats_stop(supervised=True, actors=2, actors_seen={**seen, "5": {}})  # one joined from elsewhere


def test_an_actor_id_outside_what_a_learner_accepts_is_refused_at_start(capsys):
    for actor_id in ("1024", "-1"):
        assert main(["actor", "--run-id", "x", "--actor-id", actor_id, "--wait", "1"]) == 2
        assert "--actor-id must be in [0, 1024)" in capsys.readouterr().err


def test_an_actor_that_finds_no_learner_of_its_run_gives_up_at_its_deadline_saying_why(capsys):
    """A run that has ended and one that has not started look the same to an actor that comes: nothing of
    the run is published. It gives up after --give-up-after (the old --wait) with a line that says both."""
    from zenrl.protocol.session import open_hub
    endpoint = free_endpoint()
    with open_hub([endpoint]):  # a router with no learner on it
        for flag in ("--give-up-after", "--wait"):
            assert main(["actor", "--connect", endpoint, "--run-id", "ended", flag, "1"]) == 2
            err = capsys.readouterr().err.strip().splitlines()[-1]
            assert err == (f"zenrl: error: connected to {endpoint}, but no learner published run ended there within "
                           "1 s: it has not started, or it has ended (an actor that comes after its run cannot "
                           "tell); --give-up-after S waits longer"), err


def test_an_actor_wait_without_a_deadline_is_refused(capsys, monkeypatch):
    opened = sessions_opened(monkeypatch)
    for seconds in ("0", "-1", "nan", "inf"):
        assert main(["actor", "--run-id", "x", "--give-up-after", seconds]) == 2
        assert "--give-up-after must be a number of seconds above 0" in capsys.readouterr().err, seconds
    assert opened == []


def test_a_bad_zenoh_config_is_refused_by_every_role_before_it_connects(tmp_path, capsys, monkeypatch):
    opened = sessions_opened(monkeypatch)
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: ")
    for command in (["actor", "--run-id", "x", "--wait", "1"], ["watch", "x", "--duration", "1"],
                    ["record", "x", "--out", str(tmp_path / "m.csv"), "--duration", "1"],
                    ["router", "--duration", "1"]):
        assert main([*command, "--zenoh-config", str(bad)]) == 2, command
        assert f"--zenoh-config {bad}" in capsys.readouterr().err
        assert opened == [], command  # refused before any session
    assert not (tmp_path / "m.csv").exists()


class ExitedChild:
    def __init__(self, code: int):
        self.exitcode = code

    def is_alive(self) -> bool:
        return False


def test_the_supervisor_restarts_an_actor_that_obeyed_a_stop_the_learner_never_sent(monkeypatch, tmp_path):
    from zenrl.launch import actor_restarts as actor_restarts_module
    from zenrl.launch.supervisor import Supervisor
    supervisor = Supervisor(get_algorithm("ppo").config(run_dir=str(tmp_path)), "tcp/127.0.0.1:1", False)
    actors = supervisor.actors  # the supervisor's actor restarts
    started = []
    monkeypatch.setattr(actors, "_start", lambda actor_id: started.append(actor_id))
    clock = [100.0]
    monkeypatch.setattr(actor_restarts_module.time, "monotonic", lambda: clock[0])
    actors.processes = {0: ExitedChild(0), 1: ExitedChild(-9)}
    actors.started_at = {0: 0.0, 1: 0.0}
    actors.check()
    clock[0] += 1.0  # the crashed actor's backoff (0.5 s) is over; the stopped one's grace is not
    actors.check()
    assert started == [1]
    clock[0] += actors.STOPPED_GRACE_S
    actors.check()
    assert started == [1, 0] and actors.restarts == 2


def test_a_watcher_with_the_wrong_credentials_is_told_instead_of_waiting_for_ever(tmp_path, capsys):
    from zenrl.protocol.session import open_hub
    dictionary = tmp_path / "users.txt"
    dictionary.write_text("actor:correct-horse\n")
    hub_config = credentials(tmp_path / "hub.json5", dictionary)
    wrong = tmp_path / "wrong.json5"
    wrong.write_text(json.dumps({"transport": {"auth": {"usrpwd": {"user": "actor", "password": "battery-staple"}}}}))
    endpoint = free_endpoint()
    with open_hub([endpoint], config_file=hub_config):
        started = time.monotonic()
        assert main(["watch", "x", "--connect", endpoint, "--duration", "2", "--zenoh-config", str(wrong)]) == 2
        assert time.monotonic() - started < EVENT_S  # told at its deadline, not left waiting
    assert f"could not reach {endpoint}" in capsys.readouterr().err


def test_a_config_that_actors_would_refuse_is_refused_at_start(tmp_path, capsys):
    for flags in (["--actors", "5000"], ["--envs-per-actor", "5000"], ["--hidden", "4096,64"]):
        assert main(["train", "--algo", "ppo", *flags, "--run-dir", str(tmp_path / "r")]) == 2, flags
        assert "more than an actor accepts" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_a_port_whose_last_connection_sits_in_time_wait_counts_as_free():
    """After a processes-mode run the default port stays in TIME_WAIT for a minute; checked without
    SO_REUSEADDR it looked taken, the next run moved to a random port, and zenrl watch dialled 7447."""
    import socket

    from zenrl.launch.rundir import port_free
    server = socket.socket()
    server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    server.bind(("127.0.0.1", 0))
    port = server.getsockname()[1]
    server.listen(1)
    client = socket.create_connection(("127.0.0.1", port))
    accepted, _ = server.accept()
    assert not port_free("127.0.0.1", port)  # listening: taken
    accepted.close()  # the side that closes first keeps the TIME_WAIT
    client.close()
    server.close()
    assert port_free("127.0.0.1", port)
