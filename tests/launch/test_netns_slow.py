"""Three hosts on one machine: the learner and two actors in their own network namespaces, joined
by veth links. The link to one actor is cut for a few seconds; the actor must reconnect by itself
and training must carry on with it. The test builds and removes its namespaces, so it needs root and
``ip netns``: without them it skips and says so, and CI (ZENRL_REQUIRE_ROOT_TESTS=1) fails instead."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.slow, pytest.mark.root(checks="that an actor reconnects by itself after its link is cut")]


def ip(*args: str, netns: str | None = None) -> None:
    command = ["ip", *(["netns", "exec", netns, "ip"] if netns else []), *args]
    subprocess.run(command, check=True, capture_output=True, text=True)


@pytest.fixture
def hosts():
    """Namespaces L (learner), A0 and A1 (actors); A_i reaches L at 10.77.i.1 over its own veth."""
    tag = uuid.uuid4().hex[:4]
    names = {"learner": f"zl{tag}", "a0": f"za0{tag}", "a1": f"za1{tag}"}
    try:
        for ns in names.values():
            subprocess.run(["ip", "netns", "add", ns], check=True, capture_output=True)
            ip("link", "set", "lo", "up", netns=ns)
        for i in (0, 1):
            learner_end, actor_end = f"vl{i}{tag}", f"va{i}{tag}"
            ip("link", "add", learner_end, "type", "veth", "peer", "name", actor_end)
            ip("link", "set", learner_end, "netns", names["learner"])
            ip("link", "set", actor_end, "netns", names[f"a{i}"])
            ip("addr", "add", f"10.77.{i}.1/24", "dev", learner_end, netns=names["learner"])
            ip("addr", "add", f"10.77.{i}.2/24", "dev", actor_end, netns=names[f"a{i}"])
            ip("link", "set", learner_end, "up", netns=names["learner"])
            ip("link", "set", actor_end, "up", netns=names[f"a{i}"])
        yield names, tag
    finally:
        for ns in names.values():
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)


def in_netns(ns: str, *args: str, **kwargs) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.Popen(["ip", "netns", "exec", ns, sys.executable, "-m", "zenrl", *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, **kwargs)


def metrics_of(line: str) -> dict | None:
    """A line of ``zenrl watch --json``, or None for any other line (or one cut short)."""
    try:
        return json.loads(line) if line.startswith("{") else None
    except json.JSONDecodeError:
        return None


def actor1_metrics(lines: list[str]) -> list[dict]:
    return [m for m in map(metrics_of, list(lines)) if m and m["role"] == "actor" and m["source_id"] == "1"]


def test_an_actor_whose_link_is_cut_reconnects_and_training_continues(tmp_path, hosts):
    names, tag = hosts
    # A short lease, so the cut outlives the Zenoh session and the actor has to reconnect for real.
    zenoh_config = tmp_path / "zenoh.json5"
    zenoh_config.write_text(json.dumps({"transport": {"link": {"tx": {"lease": 1000, "keep_alive": 4}}}}))
    run_dir = tmp_path / "run"
    common = ["--zenoh-config", str(zenoh_config)]
    learner = in_netns(names["learner"], "learner", "--listen", "tcp/0.0.0.0:7447", "--run-id", "netns",
                       "--algo", "ppo", "--actors", "2", "--steps", "50000000", "--eval-episodes", "5",
                       "--progress-every", "0", "--run-dir", str(run_dir), *common)
    actors = [in_netns(names[f"a{i}"], "actor", "--connect", f"tcp/10.77.{i}.1:7447", "--run-id", "netns",
                       "--actor-id", str(i), "--wait", "60", *common) for i in (0, 1)]
    # The watcher runs until the finally below kills it: a --duration of its own would be one more deadline,
    # shorter than the waits below add up to on a loaded machine
    watcher = in_netns(names["learner"], "watch", "netns", "--connect", "tcp/127.0.0.1:7447", "--json", *common)
    started = time.time()
    lines: list[str] = []  # the watcher's output, read as it comes
    reader = threading.Thread(target=lambda: lines.extend(watcher.stdout), daemon=True)
    reader.start()
    try:
        # Cut once actor 1 is heard from: a fixed sleep was too short when the machine was loaded
        deadline = time.monotonic() + 90
        while not actor1_metrics(lines):
            assert time.monotonic() < deadline, "actor 1 never published metrics"
            time.sleep(0.5)
        first_heard = time.time()
        time.sleep(2)
        ip("link", "set", f"va1{tag}", "down", netns=names["a1"])
        cut_at = time.time()
        # A weights message to the cut actor blocks the learner until Zenoh closes that link, 5 s on
        # (wait_before_close): the cut outlasts that, so the learner's metrics can say the actor is gone
        time.sleep(8)
        ip("link", "set", f"va1{tag}", "up", netns=names["a1"])
        healed_at = time.time()
        # Once actor 1 is heard from again, resynced, the run has shown what it must: stop it as Ctrl-C would
        deadline = time.monotonic() + 90
        while not [m for m in actor1_metrics(lines)
                   if m["timestamp"] > healed_at + 1 and m["values"]["reconnects"] >= 1]:
            if time.monotonic() > deadline:
                for process in (learner, *actors):
                    process.kill()
                outputs = [process.communicate(timeout=30)[0][-3000:] for process in (learner, *actors)]
                heard = [(round(m["timestamp"] - healed_at, 1), m["values"]["reconnects"], m["values"]["env_steps"])
                         for m in actor1_metrics(lines)][-12:]
                timeline = {"actor 1 first heard": first_heard, "cut": cut_at, "healed": healed_at}
                pytest.fail(f"actor 1 was not heard from, resynced, within 90 s of the link healing; its last metrics "
                            f"(s after the heal, reconnects, env steps): {heard}; s from the start: "
                            f"{ {k: round(t - started, 1) for k, t in timeline.items()} }; the watcher "
                            f"{'runs' if watcher.poll() is None else f'exited with {watcher.returncode}'}\n"
                            f"learner:\n{outputs[0]}\nactor 0:\n{outputs[1]}\nactor 1:\n{outputs[2]}")
            time.sleep(0.5)
        time.sleep(2)  # a few more metrics from both sides
        learner.send_signal(signal.SIGTERM)
        learner_out, _ = learner.communicate(timeout=120)
        actor_outs = [a.communicate(timeout=30)[0] for a in actors]
    finally:
        for process in (learner, *actors, watcher):
            process.kill()
    watcher.wait(timeout=30)
    reader.join(timeout=30)
    watch_out = "".join(lines)
    assert learner.returncode == 130, learner_out  # stopped by the SIGTERM, with its checkpoint and summary
    assert [a.returncode for a in actors] == [0, 0], actor_outs  # both heard Stop at the end

    messages = [m for m in map(metrics_of, watch_out.splitlines()) if m]
    actor1 = actor1_metrics(watch_out.splitlines())
    before = [m for m in actor1 if m["timestamp"] < cut_at]
    after = [m for m in actor1 if m["timestamp"] > healed_at + 1]
    assert before and after, "actor 1 was not heard from both before the cut and after it healed"
    assert not [m for m in actor1 if cut_at + 1.5 < m["timestamp"] < healed_at], "metrics crossed a cut link"
    assert after[-1]["values"]["env_steps"] > before[-1]["values"]["env_steps"]
    assert after[-1]["values"]["policy_version"] > before[-1]["values"]["policy_version"]  # new weights again
    assert before[-1]["values"]["reconnects"] == 0 and after[-1]["values"]["reconnects"] >= 1, \
        (actor_outs[1][-3000:], cut_at, healed_at)  # it resynced
    learner_metrics = [m for m in messages if m["role"] == "learner"]
    during_cut = [m["values"]["actors_alive"] for m in learner_metrics if cut_at + 6 < m["timestamp"] < healed_at]
    assert during_cut and min(during_cut) <= 1, [(round(m["timestamp"] - cut_at, 1), m["values"]["actors_alive"])
                                                 for m in learner_metrics]
    assert learner_metrics[-1]["values"]["actors_alive"] == 2
    summary = json.loads((run_dir / "summary.json").read_text())
    assert set(summary["actors_seen"]) == {"0", "1"} and summary["stopped_by"] == "SIGTERM"
