"""The whole data flow of a training run, wired in one place.

    actors --TrajectoryChunk--> zenrl/<run>/traj/<actor>  --> learner
    learner --Weights--> zenrl/<run>/weights                --> actors
    learner --Progress--> zenrl/<run>/progress  (backpressure) --> actors
    learner --RunConfig--> zenrl/<run>/config  (for actors started on other machines)
    learner --Stop--> zenrl/<run>/control                   --> actors
    every role --Metrics--> zenrl/<run>/metrics/<role>/<id>  --> watchers

``inprocess`` runs all of it in one loop on one Zenoh session (no socket), in lockstep:
an actor catches up with the learner's newest weights and credit, publishes a chunk,
and the learner handles that chunk before anything else happens, so a seeded run is
reproducible. ``processes`` runs the learner and each actor in its own spawned process
over loopback TCP, where nothing waits for anything but credit.
"""
from __future__ import annotations

import codecs
import json
import os
import secrets
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import torch

from zenrl.actors.actor import Actor
from zenrl.actors.envs import env_info
from zenrl.algos import TrainConfig, get_algorithm
from zenrl.learner.learner import CHECKPOINT, LearnerLoop
from zenrl.learner.run_files import write_json
from zenrl.protocol import RunConfig, check_run_id, encode_run_config, keys_for
from zenrl.protocol.session import DEFAULT_LISTEN, open_client, open_hub, open_session, reliable_publisher

from .options import config_from_dict


class TrainingError(RuntimeError):
    pass


def prepare(cfg: TrainConfig) -> TrainConfig:
    """Validate everything and fill in the run id and directory, before any process starts."""
    cfg.validate()
    get_algorithm(cfg.algo)
    env_info(cfg.env_id)  # raises for an unknown or unsupported env id
    if not cfg.run_id:
        cfg.run_id = f"{cfg.algo}-{secrets.token_hex(4)}"
    check_run_id(cfg.run_id)
    if not cfg.run_dir:
        cfg.run_dir = str(Path("runs") / f"{cfg.algo}-seed{cfg.seed}-{time.strftime('%Y%m%d-%H%M%S')}-{cfg.run_id[-8:]}")
    Path(cfg.run_dir).mkdir(parents=True, exist_ok=True)
    write_json(Path(cfg.run_dir) / "config.json", cfg.to_dict())
    return cfg


IDLE_GIVE_UP_S = 10.0
LOCKSTEP_TIMEOUT_S = 30.0  # one in-session Zenoh delivery takes well under a millisecond


def train(cfg: TrainConfig, resume: bool = False) -> dict:
    """Train; with ``resume``, continue ``cfg.run_dir``'s run from its checkpoint (see resume_config)."""
    cfg = prepare(cfg)
    if cfg.mode == "inprocess":
        return run_inprocess(cfg, resume)
    return run_processes(cfg, resume)


def resume_config(run_dir: str) -> TrainConfig:
    """The config of the run in ``run_dir``, checked to have a checkpoint to resume from."""
    path = Path(run_dir)
    if not (path / "config.json").exists():
        raise TrainingError(f"--resume {run_dir}: no config.json there; is it a zenrl run directory?")
    if not (path / CHECKPOINT).exists():
        raise TrainingError(f"--resume {run_dir}: no {CHECKPOINT} yet (the first one is written after "
                            "--checkpoint-every seconds)")
    cfg = config_from_dict(json.loads((path / "config.json").read_text()))
    cfg.run_dir = str(path)
    if cfg.mode == "processes":
        cfg.listen = ""  # the old endpoint may be taken now; choose again
    return cfg


def run_inprocess(cfg: TrainConfig, resume: bool = False) -> dict:
    algorithm = get_algorithm(cfg.algo)
    torch.set_num_threads(cfg.torch_threads)
    with open_session(config_file=cfg.zenoh_config or None) as session:
        actors = [Actor(cfg, algorithm, session, i, cfg.actors) for i in range(cfg.actors)]
        learner = LearnerLoop(cfg, algorithm, session, Path(cfg.run_dir), resume=resume)
        idle_since = None
        try:
            while not learner.done():
                acted = False
                for actor in actors:
                    # Zenoh delivers on its own threads even within one session: waiting for each
                    # message to arrive is what makes the run independent of thread timing.
                    actor.catch_up(learner.version, learner.consumed.get(actor.actor_id, -1), LOCKSTEP_TIMEOUT_S)
                    if actor.has_credit():
                        chunk = actor.run_chunk()
                        learner.poll_until_handled(actor.actor_id, chunk.seq, LOCKSTEP_TIMEOUT_S)
                        acted = True
                if acted:
                    idle_since = None
                    continue
                # No actor has credit, so the learner is holding every chunk: only its stalled-batch
                # update (after a few seconds without data) can go on; a long silence is a bug.
                learner.poll(max_wait_s=0.005)
                idle_since = idle_since or time.monotonic()
                if time.monotonic() - idle_since > IDLE_GIVE_UP_S:
                    raise TrainingError(f"in-process actors have had no credit for {IDLE_GIVE_UP_S:.0f} s and the "
                                        "learner has nothing to do")
        except KeyboardInterrupt:
            learner.finish("inprocess", cfg.actors, stopped_by="SIGINT")
            raise
        return learner.finish("inprocess", cfg.actors)


# --- processes mode ---------------------------------------------------------------

def choose_listen(requested: str) -> str:
    """The requested endpoint; by default 127.0.0.1:7447, or a free port when that one is taken."""
    if requested:
        return requested
    host, port = "127.0.0.1", int(DEFAULT_LISTEN.rsplit(":", 1)[1])
    if not _port_free(host, port):
        with socket.socket() as s:
            s.bind((host, 0))
            port = s.getsockname()[1]
        print(f"zenrl: {DEFAULT_LISTEN} is taken; the learner listens on tcp/{host}:{port}", file=sys.stderr)
    return f"tcp/{host}:{port}"


def _port_free(host: str, port: int) -> bool:
    with socket.socket() as s:
        try:
            s.bind((host, port))
            return True
        except OSError:
            return False


def run_processes(cfg: TrainConfig, resume: bool = False) -> dict:
    listen = choose_listen(cfg.listen)
    cfg.listen = listen
    write_json(Path(cfg.run_dir) / "config.json", cfg.to_dict())
    (Path(cfg.run_dir) / "endpoint.txt").write_text(listen + "\n")
    print(f"zenrl: run {cfg.run_id}, learner on {listen}, {cfg.actors} actor process(es), run dir {cfg.run_dir}",
          flush=True)
    summary = Supervisor(cfg, listen, resume).run()
    return summary


class ChildProcess:
    """A role of a processes-mode run in its own interpreter (``python -m zenrl.launch.child``).

    Its output is passed on, as it comes, to this process's ``sys.stdout`` and ``sys.stderr``:
    in a terminal that is the terminal, and in a notebook it is the cell, where the children's
    own file descriptors would never show. A fresh interpreter (not multiprocessing's fork, which
    hangs once a Zenoh session is open, nor its spawn, which re-imports the caller's ``__main__``)
    sees the same ``sys.path`` as this one.
    """

    def __init__(self, role: str, name: str, **kwargs):
        self.role, self.name, self.kwargs = role, name, kwargs
        self.popen: subprocess.Popen | None = None
        self.forwarders: list[threading.Thread] = []

    def start(self) -> None:
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p),
               "ZENRL_TTY": "1" if _isatty(sys.stdout) else ""}
        self.popen = subprocess.Popen([sys.executable, "-m", "zenrl.launch.child"], stdin=subprocess.PIPE,
                                      stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
        self.forwarders = [threading.Thread(target=_forward, args=(pipe, stream), daemon=True,
                                            name=f"{self.name}-{stream_name}")
                           for pipe, stream, stream_name in ((self.popen.stdout, "stdout", "out"),
                                                              (self.popen.stderr, "stderr", "err"))]
        for thread in self.forwarders:
            thread.start()
        self.popen.stdin.write((json.dumps({"role": self.role, "kwargs": self.kwargs}) + "\n").encode())
        self.popen.stdin.close()

    @property
    def pid(self) -> int:
        return self.popen.pid

    @property
    def exitcode(self) -> int | None:
        return self.popen.poll()

    def is_alive(self) -> bool:
        return self.popen.poll() is None

    def join(self, timeout: float | None = None) -> None:
        try:
            self.popen.wait(timeout)
        except subprocess.TimeoutExpired:
            return
        for thread in self.forwarders:  # the rest of its output, before anything prints after it
            thread.join(timeout=1.0)

    def kill(self) -> None:
        self.popen.kill()


def _isatty(stream) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False


def _forward(pipe, stream_name: str) -> None:
    """Copy a child's output to ``sys.<stream_name>`` as it arrives (progress lines end in \\r, not
    \\n, in a terminal, so this copies what it reads, not lines)."""
    decoder = codecs.getincrementaldecoder("utf-8")(errors="replace")
    while data := pipe.read1(65536):
        stream = getattr(sys, stream_name)
        try:
            stream.write(decoder.decode(data))
            stream.flush()
        except (ValueError, OSError):  # the stream was closed under us (interpreter shutdown)
            return
    pipe.close()


class Supervisor:
    """Runs the learner and the actors as child processes and keeps them going.

    An actor that exits or is killed is restarted after a backoff (0.5 s, doubling to 8 s while
    it keeps dying young) and rejoins with the current weights. A learner that dies ends the run
    with a TrainingError that says how to resume. SIGTERM or Ctrl-C asks the learner to stop:
    it writes its checkpoint and summary and tells the actors to stop; stragglers are killed.
    Children watch this process and stop on their own if it disappears, even after a kill -9.
    """

    BACKOFF_S = (0.5, 8.0)
    HEALTHY_S = 30.0  # an actor that lived this long starts its backoff afresh

    def __init__(self, cfg: TrainConfig, listen: str, resume: bool):
        self.cfg, self.listen, self.resume = cfg, listen, resume
        self.restarts = 0
        self.actors: dict[int, ChildProcess] = {}
        self.started_at: dict[int, float] = {}
        self.backoff: dict[int, float] = {}
        self.restart_at: dict[int, float] = {}

    def _start_actor(self, actor_id: int) -> None:
        process = ChildProcess("actor", f"zenrl-actor-{actor_id}", config=self.cfg.to_dict(), connect=self.listen,
                               actor_id=actor_id, supervisor_pid=os.getpid())
        process.start()
        self.actors[actor_id], self.started_at[actor_id] = process, time.monotonic()

    def _check_actors(self) -> None:
        now = time.monotonic()
        for actor_id, process in self.actors.items():
            if process.is_alive() or actor_id in self.restart_at or process.exitcode == 0:
                continue  # exit code 0: it was told to stop
            lived = now - self.started_at[actor_id]
            delay = self.BACKOFF_S[0] if lived > self.HEALTHY_S else min(
                self.backoff.get(actor_id, self.BACKOFF_S[0] / 2) * 2, self.BACKOFF_S[1])
            self.backoff[actor_id] = delay
            self.restart_at[actor_id] = now + delay
            print(f"zenrl: actor {actor_id} exited (code {process.exitcode}); restarting in {delay:.1f} s",
                  file=sys.stderr, flush=True)
        for actor_id, when in list(self.restart_at.items()):
            if now >= when:
                del self.restart_at[actor_id]
                self._start_actor(actor_id)
                self.restarts += 1

    def run(self) -> dict:
        learner = ChildProcess("learner", "zenrl-learner", config=self.cfg.to_dict(), listen=self.listen,
                               resume=self.resume, supervisor_pid=os.getpid())
        interrupted = []
        previous = signal.signal(signal.SIGTERM, lambda *_: interrupted.append("SIGTERM"))
        learner.start()
        try:
            for actor_id in range(self.cfg.actors):
                self._start_actor(actor_id)
            while learner.is_alive():
                try:
                    learner.join(timeout=0.2)
                except KeyboardInterrupt:
                    interrupted.append("SIGINT")
                if interrupted:
                    break
                self._check_actors()
            if interrupted and learner.is_alive():
                print(f"zenrl: {interrupted[0]}: stopping; the learner writes its checkpoint and summary",
                      file=sys.stderr, flush=True)
                os.kill(learner.pid, signal.SIGTERM)
                learner.join(timeout=30)
        finally:
            signal.signal(signal.SIGTERM, previous)
            for process in [*self.actors.values(), learner]:
                process.join(timeout=5 if process is not learner else 0)
                if process.is_alive():
                    process.kill()
                    process.join(timeout=5)
        summary_path = Path(self.cfg.run_dir) / "summary.json"
        if learner.exitcode != 0 or not summary_path.exists():
            raise TrainingError(f"the learner exited with code {learner.exitcode}; its last checkpoint is in "
                                f"{self.cfg.run_dir}: continue with zenrl train --resume {self.cfg.run_dir}")
        summary = json.loads(summary_path.read_text())
        summary["actor_restarts"] = self.restarts
        write_json(summary_path, summary)
        if interrupted:
            raise KeyboardInterrupt
        return summary


class StopRequested:
    """Becomes true on SIGTERM or SIGINT, or when the supervising process is gone."""

    def __init__(self, supervisor_pid: int | None = None):
        self.supervisor_pid = supervisor_pid
        self.signal: str | None = None
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, self._on_signal)

    def _on_signal(self, signum, _frame) -> None:
        self.signal = signal.Signals(signum).name

    def __bool__(self) -> bool:
        if self.supervisor_pid is not None and os.getppid() != self.supervisor_pid:
            self.signal = self.signal or "supervisor gone"
        return self.signal is not None


def learner_main(config: dict, listen: str, connect: str = "", resume: bool = False,
                 supervisor_pid: int | None = None) -> None:
    """A learner process: listens on ``listen``, learns until the budget, the solve or a stop request,
    then checkpoints, evaluates and writes the summary."""
    cfg = config_from_dict(config)
    torch.set_num_threads(cfg.torch_threads)
    algorithm = get_algorithm(cfg.algo)
    stop = StopRequested(supervisor_pid)
    with open_hub(listen=[listen] if listen else [], connect=[connect] if connect else [],
                  config_file=cfg.zenoh_config or None) as session:
        config_pub = reliable_publisher(session, keys_for(cfg.run_id).config)
        encoded_config = encode_run_config(RunConfig(cfg.run_id, cfg.to_dict()))
        learner = LearnerLoop(cfg, algorithm, session, Path(cfg.run_dir), resume=resume)
        last_config = 0.0
        while not learner.done() and not stop:
            learner.poll(max_wait_s=0.05)
            if time.monotonic() - last_config > 1.0:
                config_pub.put(encoded_config)
                last_config = time.monotonic()
        if stop:
            print(f"zenrl learner: {stop.signal}: stopping at {learner.env_steps:,} env steps", file=sys.stderr,
                  flush=True)
        summary = learner.finish(cfg.mode, cfg.actors, stopped_by=stop.signal)
        for _ in range(3):  # Stop is tiny; repeat it so an actor mid-reconnect still hears it
            learner.stop_actors()
            time.sleep(0.05)
    print_summary(summary)


def actor_main(config: dict, connect: str, actor_id: int, supervisor_pid: int | None = None) -> None:
    """An actor process: connects to the learner and acts until it says Stop (or the supervisor is gone)."""
    cfg = config_from_dict(config)
    torch.set_num_threads(1)
    stop = StopRequested(supervisor_pid)
    with open_client([connect], config_file=cfg.zenoh_config or None) as session:
        Actor(cfg, get_algorithm(cfg.algo), session, actor_id, cfg.actors).run(keep_going=lambda: not stop)


def print_result(summary: dict) -> None:
    """One line: solved or not, the greedy evaluation, steps and time."""
    solved = (f"solved at {summary['solved_wall_s']:.1f} s / {summary['solved_env_steps']:,} env steps"
              if summary["solved"] else "not solved")
    evaluation = (f"greedy eval {summary['eval_mean']:.1f} +/- {summary['eval_std']:.1f} over "
                  f"{summary['eval_episodes']} episodes" if summary["eval_episodes"] else "no evaluation")
    print(f"[{summary['algo']}] {summary['env_id']} seed {summary['seed']} ({summary['mode']}): {solved}; "
          f"{evaluation}; {summary['env_steps']:,} env steps in {summary['wall_s']:.1f} s "
          f"({summary['env_steps_per_s']:,.0f}/s)", flush=True)


def print_summary(summary: dict) -> None:
    print_result(summary)
    print(json.dumps(summary, indent=2), flush=True)
