"""Nothing gets in: loopback by default, Zenoh's user/password authentication keeps out sessions
without the credentials, and nothing pickled is ever loaded."""
from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest
import torch

from tests.helpers import free_endpoint, make_chunk
from zenrl.algos import get_algorithm
from zenrl.launch.rundir import prepare
from zenrl.launch.supervisor import choose_listen
from zenrl.learner.checkpoints import load_checkpoint
from zenrl.learner.learner import LearnerLoop
from zenrl.learner.run_files import RunFileError
from zenrl.protocol import encode_chunk
from zenrl.protocol.session import open_session, reliable_publisher, zenoh_config


def auth_config(tmp_path, user: str, password: str):
    """A Zenoh JSON5 config for --zenoh-config: these credentials, and the learner's dictionary of users."""
    dictionary = tmp_path / "users.txt"
    dictionary.write_text("actor:correct-horse\n")
    path = tmp_path / f"{user}-{password}.json5"
    path.write_text(json.dumps({"transport": {"auth": {"usrpwd": {
        "user": user, "password": password, "dictionary_file": str(dictionary)}}}}))
    return str(path)


def test_sessions_without_the_credentials_cannot_deliver_to_the_learner(tmp_path):
    endpoint = free_endpoint()
    cfg = prepare(get_algorithm("ppo").config(run_dir=str(tmp_path / "run"), run_id="auth", progress_every=0,
                                              envs_per_actor=4, chunk_steps=8))
    chunk = lambda seq: encode_chunk(make_chunk(steps=8, envs=4, run_id="auth", actor_id=0, seq=seq,  # noqa: E731
                                                policy_version=0))
    with open_session(listen=[endpoint], config_file=auth_config(tmp_path, "actor", "correct-horse")) as session:
        learner = LearnerLoop(cfg, get_algorithm("ppo"), session, tmp_path / "run")
        intruders = [None, auth_config(tmp_path, "actor", "wrong"), auth_config(tmp_path, "mallory", "x")]
        for config_file in intruders:
            with open_session(connect=[endpoint], config_file=config_file) as intruder:
                publisher = reliable_publisher(intruder, learner.keys.traj(0))
                for seq in range(20):
                    publisher.put(chunk(seq))
                    time.sleep(0.05)
                    learner.poll()
                assert not publisher.matching_status.matching
        # nothing arrived, not even to be refused
        assert learner.env_steps == 0 and learner.admission.rejections() == {}

        with open_session(connect=[endpoint], config_file=auth_config(tmp_path, "actor", "correct-horse")) as actor:
            publisher = reliable_publisher(actor, learner.keys.traj(0))
            deadline = time.monotonic() + 10
            while not publisher.matching_status.matching and time.monotonic() < deadline:
                time.sleep(0.01)
            publisher.put(chunk(0))
            deadline = time.monotonic() + 5
            while learner.env_steps == 0 and time.monotonic() < deadline:
                learner.poll(max_wait_s=0.05)
        assert learner.env_steps == 32  # the same message, with the credentials, is delivered


ALL_INTERFACES = ["tcp/0.0.0.0:7447", "tcp/[::]:7447", "tcp/[::0]:7611", "tcp/[0:0:0:0:0:0:0:0]:7611", "tcp/0:7447",
                  "tcp/[::ffff:0.0.0.0]:7447", "udp/0.0.0.0:7447#iface=lo", "tcp/[::%lo]:7447"]
ONE_INTERFACE = ["tcp/127.0.0.1:7447", "tcp/[::1]:7447", "tcp/localhost:7447", "tcp/10.0.0.1:7447"]


def test_default_endpoint_is_loopback_and_all_interfaces_are_warned_about(capsys):
    assert choose_listen("").startswith("tcp/127.0.0.1:")
    capsys.readouterr()  # where another run holds 7447, choose_listen says it moves to a free port
    for endpoint in ONE_INTERFACE:
        zenoh_config(listen=[endpoint])
        assert capsys.readouterr().err == "", endpoint
    for endpoint in ALL_INTERFACES:  # the unspecified address however it is spelled
        zenoh_config(listen=[endpoint])
        assert "warning: listening on all interfaces" in capsys.readouterr().err, endpoint


@pytest.mark.slow
@pytest.mark.parametrize("role", ["router", "learner"])
def test_every_role_that_listens_warns_of_all_interfaces_however_they_are_spelled(role, tmp_path):
    """The router and the learner (zenrl train's learner is the same role) each warn, for [::0] and the
    eight zeros alike."""
    for host in ("[::0]", "[0:0:0:0:0:0:0:0]"):
        port = free_endpoint().rpartition(":")[2]
        command = {"router": ["router", "--duration", "1"],
                   "learner": ["learner", "--run-id", "warn", "--algo", "ppo", "--steps", "64", "--batch-steps", "64",
                               "--minibatch-size", "64", "--eval-episodes", "1", "--run-dir", str(tmp_path / host)]}
        process = subprocess.Popen([sys.executable, "-m", "zenrl", *command[role], "--listen", f"tcp/{host}:{port}"],
                                   stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        lines = []
        try:  # the learner would wait for actors: read until the warning, or until the command ends
            for line in process.stderr:
                lines.append(line)
                if "warning: listening on all interfaces" in line:
                    break
        finally:
            process.kill()
            process.wait(timeout=60)
        assert "warning: listening on all interfaces" in "".join(lines), (host, lines)


class Payload:
    def __reduce__(self):
        return (print, ("pickle executed",))


def test_a_checkpoint_holding_pickled_objects_is_refused(tmp_path, capsys):
    path = tmp_path / "model.pt"
    torch.save({"policy": {}, "sneaky": Payload()}, path)
    with pytest.raises(RunFileError, match="not a readable zenrl checkpoint .it holds pickled objects"):
        load_checkpoint(path)
    assert "pickle executed" not in capsys.readouterr().out


def test_msgpack_extension_types_are_refused():
    import msgpack

    from zenrl.protocol import ProtocolError, decode_stop
    payload = msgpack.packb({"schema": 1, "kind": "stop", "run_id": "r", "reason": msgpack.ExtType(1, b"x")})
    with pytest.raises(ProtocolError) as error:
        decode_stop(payload, "r")
    assert error.value.reason == "malformed"
