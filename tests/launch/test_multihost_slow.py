"""Six hosts on one machine, joined through a plain ``zenrl router``: a hub namespace runs the router, a
learner namespace and four actor namespaces each reach it over their own veth link, and nothing else
(the learner listens only on its own loopback, and the hub does not forward IP between links). Mid-run
one actor is killed with SIGKILL and, once the learner has seen it go, a new ``zenrl actor`` process
with its id takes its place; the run must still solve, with the new actor's chunks taken and no
message refused. The run has no --stop-when-solved: the test ends it (SIGTERM, which writes the
summary) once it has solved and taken the successor's chunks, in whichever order a machine's speed
gives, so a fast machine cannot solve before the successor joins. An actor that comes after the run
has ended gives up at its --give-up-after, saying why. Like test_netns_slow.py, the test builds and removes
its namespaces, needs root and ``ip netns``, and skips (or fails under ZENRL_REQUIRE_ROOT_TESTS=1)
without them."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

from tests.launch.test_netns_slow import REPO, ip

ACTORS = 4
LEARNER_LINK = ACTORS  # the learner's link is 10.78.4.0/24; actor i's is 10.78.i.0/24
HUB_PORT = 7447
RUN_ID = "multihost"
RESTARTED = 2  # the actor that is killed and started again
# The successor of the killed actor is a new process started with the others, so that importing torch
# (5 s on an idle machine, 20 s on a busy one) is done before the kill: a cold start took as long as the
# run has left to solve, and a run that solved before the successor came would leave its restart untested.
HELD = ("import sys; import zenrl.cli.commands; print('loaded', flush=True); sys.stdin.readline(); "
        "from zenrl.cli.entry import main; sys.argv[0] = 'zenrl'; sys.exit(main())")

pytestmark = [pytest.mark.slow, pytest.mark.root(checks="that a run through a router across six hosts solves "
                                                         "while an actor is killed and replaced")]


def hub_address(link: int) -> str:
    return f"10.78.{link}.1"


def host_address(link: int) -> str:
    return f"10.78.{link}.2"


@pytest.fixture
def hub_and_spokes():
    """Namespaces hub, learner and a0..a3; each but the hub has one veth to the hub, link k being
    10.78.k.0/24 with the hub at .1. Teardown kills whatever still runs in them, then deletes them."""
    tag = uuid.uuid4().hex[:4]
    names = {"hub": f"zmh{tag}", "learner": f"zml{tag}", **{f"a{i}": f"zma{i}{tag}" for i in range(ACTORS)}}
    spokes = [("learner", LEARNER_LINK)] + [(f"a{i}", i) for i in range(ACTORS)]
    try:
        for ns in names.values():
            subprocess.run(["ip", "netns", "add", ns], check=True, capture_output=True)
            ip("link", "set", "lo", "up", netns=ns)
        for host, link in spokes:
            hub_end, host_end = f"vmh{link}{tag}", f"vms{link}{tag}"
            ip("link", "add", hub_end, "type", "veth", "peer", "name", host_end)
            ip("link", "set", hub_end, "netns", names["hub"])
            ip("link", "set", host_end, "netns", names[host])
            ip("addr", "add", f"{hub_address(link)}/24", "dev", hub_end, netns=names["hub"])
            ip("addr", "add", f"{host_address(link)}/24", "dev", host_end, netns=names[host])
            ip("link", "set", hub_end, "up", netns=names["hub"])
            ip("link", "set", host_end, "up", netns=names[host])
        yield names
    finally:
        for ns in names.values():  # a safety net: the test itself kills every process it started
            pids = subprocess.run(["ip", "netns", "pids", ns], capture_output=True, text=True).stdout.split()
            for pid in pids:
                try:
                    os.kill(int(pid), signal.SIGKILL)
                except (ProcessLookupError, ValueError):
                    pass
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)


class Hosts:
    """The processes the test starts, each in a namespace, each writing its output to its own log file."""

    def __init__(self, names: dict[str, str], log_dir: Path):
        self.names, self.log_dir = names, log_dir
        self.started: list[tuple[str, subprocess.Popen, Path]] = []
        log_dir.mkdir()

    def start(self, host: str, label: str, *args: str, held: bool = False) -> subprocess.Popen:
        """``zenrl ARGS`` in ``host``'s namespace. ``held``: a process that loads the command line and then
        waits for a line on its stdin (see release) before it runs ``zenrl ARGS`` (zenrl's own entry point,
        so everything from opening its Zenoh session on is as in ``python -m zenrl``)."""
        log = self.log_dir / f"{len(self.started)}-{label}.log"
        env = {**os.environ, "PYTHONPATH": str(REPO), "PYTHONUNBUFFERED": "1"}
        program = ["-c", HELD, *args] if held else ["-m", "zenrl", *args]
        with open(log, "w") as out:  # `ip netns exec` execs the command: the Popen's pid is zenrl's
            process = subprocess.Popen(["ip", "netns", "exec", self.names[host], sys.executable, *program], env=env,
                                       stdin=subprocess.PIPE if held else subprocess.DEVNULL, stdout=out,
                                       stderr=subprocess.STDOUT, text=True)
        self.started.append((label, process, log))
        return process

    @staticmethod
    def release(process: subprocess.Popen) -> None:
        process.stdin.write("go\n")
        process.stdin.close()

    def kill_all(self) -> None:
        for _, process, _ in self.started:
            if process.poll() is None:
                process.kill()
        for _, process, _ in self.started:
            try:
                process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                pass

    def dump(self) -> None:
        for label, process, log in self.started:
            print(f"===== {label} (pid {process.pid}, exit {process.returncode}) =====\n{log.read_text()[-6000:]}")


def metrics(watch_log: Path) -> list[dict]:
    """The metrics messages the watcher has printed so far (JSON lines)."""
    out = []
    for line in watch_log.read_text().splitlines():
        if line.startswith("{"):
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:  # the line being written
                pass
    return out


def wait_for(what: str, condition, timeout_s: float, *watched: subprocess.Popen):
    """Poll ``condition()`` until it returns something truthy; fail naming ``what`` at the deadline, or
    at once when one of ``watched`` has exited."""
    deadline = time.monotonic() + timeout_s
    while True:
        if result := condition():
            return result
        exited = [p.pid for p in watched if p.poll() is not None]
        assert not exited, f"waiting for {what}: process(es) {exited} exited"
        assert time.monotonic() < deadline, f"{what}: not within {timeout_s:.0f} s"
        time.sleep(0.2)


def test_four_actors_through_a_router_one_restarted_mid_run_and_the_run_solves(tmp_path, hub_and_spokes):
    names = hub_and_spokes
    hosts = Hosts(names, tmp_path / "logs")
    run_dir = tmp_path / "run"
    hub = f"tcp/{hub_address(LEARNER_LINK)}:{HUB_PORT}"
    failed = True
    try:
        # The learner cannot be reached from an actor's host: there is no route to its link
        probe = subprocess.run(["ip", "netns", "exec", names["a0"], sys.executable, "-c",
                                "import socket; socket.create_connection((%r, 7448), timeout=2)"
                                % host_address(LEARNER_LINK)], capture_output=True, text=True, timeout=30)
        assert probe.returncode != 0 and "unreachable" in probe.stderr.lower(), probe.stderr

        # All at once: every role keeps trying to reach the router until it listens
        started = time.monotonic()
        router = hosts.start("hub", "router", "router", "--listen", f"tcp/0.0.0.0:{HUB_PORT}", "--duration", "300")
        router_log = hosts.started[-1][2]
        learner = hosts.start("learner", "learner", "learner", "--listen", "tcp/127.0.0.1:7448", "--connect", hub,
                              "--run-id", RUN_ID, "--algo", "ac", "--actors", str(ACTORS),
                              "--steps", "3000000", "--eval-episodes", "5",
                              "--progress-every", "0", "--run-dir", str(run_dir))
        watcher = hosts.start("hub", "watch", "watch", RUN_ID, "--connect", f"tcp/127.0.0.1:{HUB_PORT}", "--json",
                              "--duration", "300")
        watch_log = hosts.started[-1][2]
        actors = {i: hosts.start(f"a{i}", f"actor{i}", "actor", "--connect", f"tcp/{hub_address(i)}:{HUB_PORT}",
                                 "--run-id", RUN_ID, "--actor-id", str(i), "--wait", "60") for i in range(ACTORS)}
        first = actors[RESTARTED]
        successor = hosts.start(f"a{RESTARTED}", f"actor{RESTARTED}-successor", "actor", "--connect",
                                f"tcp/{hub_address(RESTARTED)}:{HUB_PORT}", "--run-id", RUN_ID,
                                "--actor-id", str(RESTARTED), "--wait", "60", held=True)
        successor_log = hosts.started[-1][2]
        # Imported only now, while the hosts start: torch takes seconds to load on a busy machine
        from zenrl.algos import get_algorithm
        from zenrl.launch.options import config_from_dict
        from zenrl.protocol.credit import credit_window
        wait_for("the router to listen", lambda: "listening on" in router_log.read_text(), 90, router)

        # Kill actor 2 once the learner has taken one of its chunks: an actor publishes a chunk only while
        # fewer than its credit window are unconsumed, so window + 1 published means one was consumed.
        config = json.loads(wait_for("the learner's config.json", lambda: (run_dir / "config.json").exists()
                                     and (run_dir / "config.json").read_text(), 90, learner))
        cfg = config_from_dict(config)
        window = credit_window(get_algorithm(cfg.algo).chunks_per_update(cfg), ACTORS, cfg.lead_chunks)
        chunk_steps = cfg.chunk_steps * cfg.envs_per_actor

        def actor_reports(pid: int, min_steps: int) -> list[dict]:
            return [m for m in metrics(watch_log) if m["role"] == "actor" and m["source_id"] == str(RESTARTED)
                    and m["pid"] == pid and m["values"]["env_steps"] >= min_steps]

        before = wait_for(f"actor {RESTARTED} to publish {window + 1} chunks (one consumed by the learner)",
                          lambda: actor_reports(first.pid, (window + 1) * chunk_steps), 90, learner, watcher, first)
        assert before[-1]["values"]["reconnects"] == 0  # so none of its chunks was lost and written off
        wait_for(f"the learner to see all {ACTORS} actors alive", lambda: [
            m for m in metrics(watch_log) if m["role"] == "learner" and m["values"]["actors_alive"] == ACTORS], 60,
            learner, watcher)
        wait_for("the successor to load zenrl", lambda: "loaded" in successor_log.read_text(), 90, successor)
        first.send_signal(signal.SIGKILL)
        killed_at, kill_s = time.time(), time.monotonic() - started
        first.wait(timeout=10)

        def learner_after_kill() -> list[dict]:
            return [m for m in metrics(watch_log) if m["role"] == "learner" and m["timestamp"] > killed_at]

        # As a supervisor would, start the successor once the actor is gone: once the learner, through the
        # router, has seen its liveliness token go
        wait_for(f"the learner to see actor {RESTARTED} gone (actors_alive {ACTORS - 1})",
                 lambda: [m for m in learner_after_kill() if m["values"]["actors_alive"] == ACTORS - 1], 30,
                 learner, watcher)
        hosts.release(successor)
        released_at = time.time()
        # The learner's weights version just after the kill bounds every version the killed process acted with
        version_at_kill = learner_after_kill()[0]["values"]["weights_version"]

        # The run goes on until both have happened, in either order: it solved, and it took a chunk of the
        # successor's (window + 1 published means one consumed)
        wait_for("the run to solve (the mean of 100 returns at -100 or above)", lambda: [
            m for m in metrics(watch_log) if m["role"] == "learner" and m["values"]["episodes"] >= 100
            and m["values"]["recent_return"] >= -100], 240, learner, watcher)
        wait_for("the learner to take a chunk of the successor's",
                 lambda: actor_reports(successor.pid, (window + 1) * chunk_steps), 120, learner, watcher, successor)
        learner.send_signal(signal.SIGTERM)
        try:
            learner.wait(timeout=120)
        except subprocess.TimeoutExpired:
            raise AssertionError("the learner did not end within 120 s of its SIGTERM") from None
        learner_end_s = time.monotonic() - started
        assert learner.returncode == 130, f"the learner exited {learner.returncode}, not 130 (stopped by SIGTERM)"
        learner_log = next(log for label, _, log in hosts.started if label == "learner").read_text()
        assert f"start actors with zenrl actor --connect {hub} " in learner_log, \
            "the learner's hint must name the router, the one endpoint actors on other hosts can reach"
        for i, process in [*actors.items(), (f"{RESTARTED}'s successor", successor)]:
            if process is not first:
                try:
                    process.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    raise AssertionError(f"actor {i} did not stop within 30 s of the learner's end") from None
                assert process.returncode == 0, f"actor {i} exited {process.returncode}, not 0 (Stop heard)"
        assert first.returncode == -signal.SIGKILL

        summary = json.loads((run_dir / "summary.json").read_text())
        seen = summary["actors_seen"]
        assert summary["solved"] is True and summary["stopped_by"] == "SIGTERM", summary
        assert summary["rejected"] == {}, summary["rejected"]
        assert set(seen) == {str(i) for i in range(ACTORS)} and all(s["chunks"] > 0 for s in seen.values()), seen
        after = actor_reports(successor.pid, chunk_steps)
        assert after, "the run ended before the successor published a chunk"
        # Chunks acted by weights newer than any the killed process can have held: the new process's
        assert seen[str(RESTARTED)]["last_policy_version"] > version_at_kill, \
            f"no chunk of the successor was taken: actors_seen {seen}, learner at v{version_at_kill} at the kill"
        assert after[-1]["values"]["renumbered"] == 0, after[-1]  # it numbered on from Progress, unforced
        # Through the router the learner saw the successor's liveliness come
        alive = [m["values"]["actors_alive"] for m in learner_after_kill()]
        assert alive[-1] == ACTORS, f"actors alive in the learner's metrics after the kill: {alive}"

        # An actor that comes after its run has ended finds nothing of it on the router, as if it had not
        # started: it gives up at its deadline, saying both, instead of waiting for ever
        late = hosts.start("a0", "late actor", "actor", "--connect", f"tcp/{hub_address(0)}:{HUB_PORT}",
                           "--run-id", RUN_ID, "--actor-id", "0", "--give-up-after", "5")
        late_log = hosts.started[-1][2]
        try:
            late.wait(timeout=120)
        except subprocess.TimeoutExpired:
            raise AssertionError("an actor that came after the run did not give up within 120 s") from None
        assert late.returncode == 2 and "it has not started, or it has ended" in late_log.read_text(), \
            late_log.read_text()[-2000:]
        router.send_signal(signal.SIGTERM)
        router.wait(timeout=10)
        assert router.returncode == 0
        failed = False
        print(f"\nkilled actor {RESTARTED} at {kill_s:.1f} s (weights v{version_at_kill:.0f}); its successor, "
              f"released {released_at - killed_at:.1f} s later, reported its first chunk "
              f"{after[0]['timestamp'] - released_at:.1f} s after that; the learner solved at "
              f"{summary['solved_wall_s']} s of its own clock ({summary['solved_env_steps']:,} env steps) and "
              f"ended at {learner_end_s:.1f} s; actors_seen {seen}")
    finally:
        hosts.kill_all()
        if failed:
            hosts.dump()
            if (run_dir / "summary.json").exists():
                print(f"===== summary.json =====\n{(run_dir / 'summary.json').read_text()}")
