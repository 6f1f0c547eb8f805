"""What the tests share: the tiers and the fixtures more than one file uses.

The tests live in folders by subject (protocol, algos, learner, actors, rundirs, launch, cli, api, project,
bench), a file to a topic. Tiers (markers registered in pyproject.toml):

    python -m pytest -m "not slow"     # the fast tier, for every change
    python -m pytest                   # everything, as the README and CI run it

A file is of one tier: the tests of a ``test_*_slow.py`` file are all marked ``slow`` (they train for real
or start processes), and no other file holds a slow test; a topic with tests of both tiers has two files,
``test_topic.py`` and ``test_topic_slow.py``. tests/project/test_tiers.py checks it. A fast test waits
on events, never on a wall-clock gap: it waits for what it expects up to ``helpers.EVENT_S`` (so only a
hang fails it), or moves a fake clock (``helpers.FakeClock``).

``root`` tests build network namespaces (``ip netns``). Without root they skip, saying what went
unchecked, unless ZENRL_REQUIRE_ROOT_TESTS=1 (CI sets it): then they fail, so a CI machine that cannot
run them cannot pass.
"""
from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest


def can_build_namespaces() -> str:
    """'' when this process can create network namespaces, else why not."""
    if not hasattr(os, "geteuid") or os.geteuid() != 0:
        return "not running as root"
    if shutil.which("ip") is None:
        return "no `ip` command (iproute2)"
    probe = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True)
    return "" if probe.returncode == 0 else f"`ip netns` fails: {probe.stderr.strip()}"


def pytest_collection_modifyitems(config, items):
    root_tests = [item for item in items if item.get_closest_marker("root")]
    if not root_tests:
        return
    missing = can_build_namespaces()
    if not missing:
        return
    if os.environ.get("ZENRL_REQUIRE_ROOT_TESTS") == "1":
        for item in root_tests:  # they run, and _root_required fails them with the reason
            item.user_properties.append(("root_missing", missing))
        return
    for item in root_tests:
        unchecked = item.get_closest_marker("root").kwargs.get("checks", "a guarantee across machines")
        item.add_marker(pytest.mark.skip(reason=f"needs root and `ip netns` ({missing}); unchecked: {unchecked}. "
                                                "CI runs it (ZENRL_REQUIRE_ROOT_TESTS=1)"))


@pytest.fixture(autouse=True)
def _root_required(request):
    """With ZENRL_REQUIRE_ROOT_TESTS=1, a root test on a machine that cannot run it fails at once."""
    missing = dict(request.node.user_properties).get("root_missing")
    if missing:
        pytest.fail(f"ZENRL_REQUIRE_ROOT_TESTS=1, but this machine cannot build network namespaces: {missing}")


@pytest.fixture
def session():
    """A Zenoh peer session of its own, closed after the test."""
    from zenrl.protocol.session import open_session
    with open_session() as s:
        yield s


@pytest.fixture(scope="session")
def finished_runs(tmp_path_factory) -> dict[str, Path]:
    """A finished tiny in-process PPO run and DQN run, made once for the whole session. Read them only;
    a test that changes a run works on a copy (``ppo_copy``)."""
    from tests.helpers import TINY_FLAGS
    from zenrl.cli.commands import main
    root = tmp_path_factory.mktemp("finished")
    for algo, steps in (("ppo", "4096"), ("dqn", "1500")):
        assert main(["train", "--algo", algo, *TINY_FLAGS, "--steps", steps, "--run-dir", str(root / algo)]) == 0
    return {"ppo": root / "ppo", "dqn": root / "dqn"}


@pytest.fixture
def ppo_copy(finished_runs, tmp_path) -> Path:
    """A copy of the finished tiny PPO run, for a test to change."""
    shutil.copytree(finished_runs["ppo"], tmp_path / "ppo")
    return tmp_path / "ppo"
