"""Who can reach a run: every role listens on loopback unless told otherwise and warns of all interfaces
however they are spelled, and Zenoh's user/password authentication keeps out sessions without the
credentials."""
from __future__ import annotations

import subprocess
import sys

import pytest

from tests.helpers import free_endpoint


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
