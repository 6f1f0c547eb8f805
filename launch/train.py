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
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import torch
import zenoh

from zenrl.actors.actor import Actor
from zenrl.actors.envs import env_info
from zenrl.algos import ConfigError, TrainConfig, get_algorithm
from zenrl.learner.checkpoints import CHECKPOINT, VISITED, load_learner
from zenrl.learner.learner import LearnerLoop
from zenrl.learner.run_files import (MetricsLog, RunFileError, check_metrics, load_checkpoint, read_json,
                                      write_json)
from zenrl.protocol import ProtocolError, RunConfig, check_run_id, encode_run_config, keys_for
from zenrl.protocol.codec import check_run_config_sizes
from zenrl.protocol.session import DEFAULT_LISTEN, open_client, open_hub, open_session, reliable_publisher

from .options import config_from_dict
from .spawn import release_early, start_interpreter, take_early


class TrainingError(RuntimeError):
    pass


RUN_FILES = ("config.json", "metrics.csv", CHECKPOINT, "summary.json", VISITED, "endpoint.txt")


def prepare(cfg: TrainConfig, resume: bool = False, overwrite: bool = False) -> TrainConfig:
    """Validate everything and fill in the run id and directory, before any process starts and before
    any file is touched. A directory that holds a run is refused unless this is its ``resume``, or
    ``overwrite`` says to replace it."""
    cfg.validate()
    get_algorithm(cfg.algo)
    try:  # a config its actors would refuse (they check what a stranger could send them) never starts
        check_run_config_sizes(cfg.to_dict())
    except ProtocolError as exc:
        raise ConfigError(f"{exc}: more than an actor accepts") from None
    env_info(cfg.env_id)  # raises for an unknown or unsupported env id
    check_zenoh_config(cfg.zenoh_config)
    check_endpoint("--listen", cfg.listen)
    if not cfg.run_id:
        cfg.run_id = f"{cfg.algo}-{secrets.token_hex(4)}"
    check_run_id(cfg.run_id)
    if not cfg.run_dir:
        stamp = time.strftime('%Y%m%d-%H%M%S')
        cfg.run_dir = str(Path("runs") / f"{cfg.algo}-seed{cfg.seed}-{stamp}-{cfg.run_id[-8:]}")
    run_dir = Path(cfg.run_dir)
    check_run_dir(run_dir)
    existing = [name for name in RUN_FILES if (run_dir / name).exists()]
    others = sorted(p.name for p in run_dir.iterdir() if p.name not in (*RUN_FILES, "figures")) \
        if run_dir.is_dir() else []
    if others and not resume:
        # Not a run's directory (it could be / or a home directory): run files go in a directory of their own
        raise TrainingError(f"--run-dir {run_dir} holds other files ({', '.join(others[:3])}"
                            f"{', ...' if len(others) > 3 else ''}): give a new or empty directory")
    if existing and not resume:
        if not overwrite:
            advice = (f"continue it with zenrl train --resume {run_dir}, or replace it with --overwrite"
                      if (run_dir / CHECKPOINT).exists() else "it has no checkpoint to resume; replace it with "
                      "--overwrite")
            raise TrainingError(f"--run-dir {run_dir} holds a run already ({', '.join(existing)}): {advice}")
        for name in existing:
            (run_dir / name).unlink()
        shutil.rmtree(run_dir / "figures", ignore_errors=True)  # zenrl plot's, of the run replaced
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        write_json(run_dir / "config.json", cfg.to_dict())
    except OSError as exc:
        raise TrainingError(f"--run-dir {run_dir}: {exc.strerror or exc}") from None
    return cfg


def check_run_dir(run_dir: Path, flag: str = "--run-dir") -> None:
    """A directory that can be made and written to: not a file, not under /proc, /sys or /dev. ``flag``
    names the setting it came from in the error."""
    resolved = Path(os.path.abspath(run_dir))
    for system in ("/proc", "/sys", "/dev"):
        if resolved.is_relative_to(system) and not resolved.is_relative_to("/dev/shm"):
            raise TrainingError(f"{flag} {run_dir}: under {system}, which holds the kernel's files, not yours")
    for parent in (resolved, *resolved.parents):
        if parent.exists():
            if not parent.is_dir():
                raise TrainingError(f"{flag} {run_dir}: {parent} is a file, not a directory")
            if not os.access(parent, os.W_OK | os.X_OK):
                raise TrainingError(f"{flag} {run_dir}: {parent} is not writable")
            break


def check_endpoint(flag: str, endpoint: str) -> None:
    """An endpoint Zenoh can use, <protocol>/<address> (tcp/127.0.0.1:7447), checked before anything starts."""
    if not endpoint:
        return
    try:
        zenoh.Config().insert_json5("connect/endpoints", json.dumps([endpoint]))
    except Exception:  # zenoh's Json5Err
        raise TrainingError(f"{flag} {endpoint!r}: an endpoint is <protocol>/<address>, e.g. tcp/127.0.0.1:7447") \
            from None


def check_zenoh_config(path: str) -> None:
    """A --zenoh-config file that Zenoh accepts: it exists, is JSON5, and names only keys Zenoh knows."""
    if not path:
        return
    try:
        zenoh.Config.from_file(str(path))
    except Exception as exc:  # zenoh raises ZError for all of these
        reason = " ".join(str(exc).split()).split(" at /")[0]  # drop the Rust source location
        raise TrainingError(f"--zenoh-config {path}: {reason[:300]}") from None


IDLE_GIVE_UP_S = 10.0
LOCKSTEP_TIMEOUT_S = 30.0  # one in-session Zenoh delivery takes well under a millisecond


def train(cfg: TrainConfig, resume: bool = False, overwrite: bool = False) -> dict:
    """Train; with ``resume``, continue ``cfg.run_dir``'s run from its checkpoint (see resume_config);
    with ``overwrite``, replace a run that is in ``cfg.run_dir``."""
    cfg = prepare(cfg, resume, overwrite)
    if cfg.mode == "inprocess":
        return run_inprocess(cfg, resume)
    return run_processes(cfg, resume)


def resume_config(run_dir: str, steps: int | None = None) -> TrainConfig:
    """The config of the run in ``run_dir``, once everything a resume needs is checked: config.json
    reads and validates, the checkpoint reads and fits that config (algorithm, network shapes), and
    metrics.csv has this algorithm's header and sound rows. Nothing is written before all of it holds.
    ``steps`` extends the budget; a run that finished is resumed only with it."""
    path = Path(run_dir)
    if not path.is_dir():
        raise TrainingError(f"--resume {run_dir}: no such run directory")
    if not (path / CHECKPOINT).exists():
        if not (path / "config.json").exists():
            raise TrainingError(f"--resume {run_dir}: not a run directory (no config.json)")
        raise TrainingError(f"--resume {run_dir}: no {CHECKPOINT} yet (the first one is written after "
                            "--checkpoint-every seconds), so there is nothing to resume")
    cfg = config_from_run_file(path / "config.json")
    checkpoint = load_checkpoint(path / CHECKPOINT)
    if checkpoint["config"].get("algo") != cfg.algo:
        raise TrainingError(f"--resume {run_dir}: {CHECKPOINT} is a {checkpoint['config'].get('algo')!r} "
                            f"checkpoint, config.json says {cfg.algo!r}")
    try:
        learner = load_learner(cfg, checkpoint)
    except RunFileError as exc:
        raise TrainingError(f"--resume {run_dir}: {CHECKPOINT} does not fit config.json ({exc})") from None
    check_metrics(path / "metrics.csv", MetricsLog.BASE_COLUMNS + tuple(
        n for n in learner.metric_names if n not in MetricsLog.BASE_COLUMNS))
    done = int(checkpoint["counters"]["env_steps"])
    summary = read_json(path / "summary.json") if (path / "summary.json").exists() else None
    finished = summary is not None and summary.get("stopped_by") is None
    if steps is None and finished:
        raise TrainingError(f"--resume {run_dir}: the run has already finished ({done:,} env steps, "
                            f"{'solved' if summary.get('solved') else 'not solved'}); give --steps N above "
                            f"{done:,} to train on")
    if steps is not None:
        if steps <= done:
            raise TrainingError(f"--steps {steps}: the run has done {done:,} env steps already; give more")
        cfg.steps = steps
        if summary is not None and summary.get("solved") and cfg.stop_when_solved:
            cfg.stop_when_solved = False  # it would stop again at once: the new budget is what was asked for
    cfg.run_dir = str(path)
    if cfg.mode == "processes":
        cfg.listen = ""  # the old endpoint may be taken now; choose again
    return cfg.validate()


def config_from_run_file(path: Path) -> TrainConfig:
    """A validated config from a config.json; errors name the file."""
    values = read_json(path)
    try:
        return config_from_dict(values).validate()
    except (ValueError, TypeError) as exc:
        raise RunFileError(f"{path}: {exc}") from None


def run_inprocess(cfg: TrainConfig, resume: bool = False) -> dict:
    """Every role in this process. Ctrl-C or SIGTERM stops it as it stops a processes-mode run: the
    checkpoint and summary are written, then KeyboardInterrupt is raised."""
    release_early()
    algorithm = get_algorithm(cfg.algo)
    torch.set_num_threads(cfg.torch_threads)
    if cfg.progress_every:
        print(f"zenrl: run {cfg.run_id} in-process, {cfg.actors} actor loop(s), run dir {cfg.run_dir}", flush=True)
    stop = StopRequested()
    try:
        with open_session(config_file=cfg.zenoh_config or None) as session:
            actors = [Actor(cfg, algorithm, session, i, cfg.actors) for i in range(cfg.actors)]
            learner = LearnerLoop(cfg, algorithm, session, Path(cfg.run_dir), resume=resume)
            run_lockstep(learner, actors, stop)
            summary = learner.finish("inprocess", cfg.actors, stopped_by=stop.signal)
    finally:
        stop.restore()
    if stop and summary["stopped_by"]:  # a signal during the final evaluation came after the run had ended
        raise KeyboardInterrupt(stop.signal)
    return summary


def run_lockstep(learner: LearnerLoop, actors: list[Actor], stop: StopRequested) -> None:
    idle_since = None
    while not learner.done() and not stop:
        acted = False
        for actor in actors:
            if learner.done():
                break
            # Zenoh delivers on its own threads even within one session: waiting for each
            # message to arrive is what makes the run independent of thread timing.
            actor.catch_up(learner.version, learner.credit.consumed.get(actor.actor_id, -1), LOCKSTEP_TIMEOUT_S)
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
    """Whether a listener could take the port now. SO_REUSEADDR, as Zenoh's own listener sets it: a port
    whose last connections sit in TIME_WAIT (for a minute after a run) is free to listen on."""
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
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
    print(f"zenrl: run {cfg.run_id}, learner on {listen}, {cfg.actors} actor process(es), run dir {cfg.run_dir}\n"
          f"zenrl: watch it live with: zenrl watch {cfg.run_dir}", flush=True)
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
        self.popen = take_early(self.role) or start_interpreter()
        self.forwarders = [threading.Thread(target=_forward, args=(pipe, stream), daemon=True,
                                            name=f"{self.name}-{stream_name}")
                           for pipe, stream, stream_name in ((self.popen.stdout, "stdout", "out"),
                                                              (self.popen.stderr, "stderr", "err"))]
        for thread in self.forwarders:
            thread.start()
        self.popen.stdin.write((json.dumps({"role": self.role, "kwargs": self.kwargs}) + "\n").encode())
        self.popen.stdin.flush()  # stdin stays open: it carries stop requests, and its end means we are gone

    def request_stop(self, reason: str) -> None:
        """Ask the child to stop as a signal would. A pipe, not a signal: nothing is lost while the child
        is still starting up, and a child busy with its final save reads it as just one more request."""
        try:
            self.popen.stdin.write(f"{reason}\n".encode())
            self.popen.stdin.flush()
        except (BrokenPipeError, ValueError):  # it has exited already
            pass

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
    it keeps dying young) and rejoins with the current weights; one that obeyed a Stop is restarted
    if the learner is still running 10 s later (the Stop was not the learner's). A learner that dies ends the run
    with a TrainingError that says how to resume. SIGTERM or Ctrl-C asks the learner to stop:
    it writes its checkpoint and summary and tells the actors to stop; stragglers are killed.
    Children watch this process and stop on their own if it disappears, even after a kill -9.
    """

    BACKOFF_S = (0.5, 8.0)
    HEALTHY_S = 30.0  # an actor that lived this long starts its backoff afresh
    STOPPED_GRACE_S = 10.0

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
            if process.is_alive() or actor_id in self.restart_at:
                continue
            if process.exitcode == 0:
                # It obeyed a Stop. The learner's own is followed by its exit within seconds; a learner
                # still running after STOPPED_GRACE_S never sent it (a stranger can publish a Stop).
                self.restart_at[actor_id] = now + self.STOPPED_GRACE_S
                print(f"zenrl: actor {actor_id} was told to stop; restarting it in {self.STOPPED_GRACE_S:.0f} s "
                      "unless the run ends", file=sys.stderr, flush=True)
                continue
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

    STOP_TIMEOUT_S = 60.0  # the learner's final checkpoint, summary and evaluation
    ACTOR_GRACE_S = 3.0  # for the actors to obey a stop request, before SIGKILL

    def run(self) -> dict:
        learner = ChildProcess("learner", "zenrl-learner", config=self.cfg.to_dict(), listen=self.listen,
                               resume=self.resume, supervisor_pid=os.getpid())
        stop = StopRequested()  # the children sit in sessions of their own: only this process hears Ctrl-C
        try:
            learner.start()
            for actor_id in range(self.cfg.actors):
                self._start_actor(actor_id)
            while learner.is_alive() and not stop:
                learner.join(timeout=0.2)
                self._check_actors()
            if stop and learner.is_alive():
                print(f"\nzenrl: {stop.signal}: stopping; the learner writes its checkpoint and summary",
                      file=sys.stderr, flush=True)
                learner.request_stop(stop.signal)
                learner.join(timeout=self.STOP_TIMEOUT_S)  # a third signal raises KeyboardInterrupt here
        except KeyboardInterrupt:
            print("zenrl: forced to stop: killing the learner and actors; the run has no final checkpoint",
                  file=sys.stderr, flush=True)
            raise
        finally:
            stop.restore()
            self._end(learner)
        self._check_learner(learner)
        summary_path = Path(self.cfg.run_dir) / "summary.json"
        summary = json.loads(summary_path.read_text())
        summary["actor_restarts"] = self.restarts
        write_json(summary_path, summary)
        if stop and summary["stopped_by"]:  # a signal during the final evaluation came after the run had ended
            raise KeyboardInterrupt(stop.signal)
        return summary

    def _end(self, learner: ChildProcess) -> None:
        """No child outlives the run: the actors are asked to stop (the learner's Stop may not have reached
        them) and have a moment to obey, then SIGKILL; a learner still running here is killed."""
        if learner.popen is not None and learner.is_alive():
            learner.kill()
            learner.join(timeout=5)
        for process in self.actors.values():  # an actor still connecting never hears the learner's Stop
            process.request_stop("SIGTERM")
        deadline = time.monotonic() + self.ACTOR_GRACE_S
        for process in self.actors.values():
            process.join(timeout=max(0.0, deadline - time.monotonic()))
            if process.is_alive():
                process.kill()
        for process in [*self.actors.values(), learner]:
            if process.popen is not None:
                process.join(timeout=5)
        for leftover in Path(self.cfg.run_dir).glob(".*.tmp"):  # a learner killed mid-write leaves its temp file
            leftover.unlink(missing_ok=True)

    def _check_learner(self, learner: ChildProcess) -> None:
        """A learner that did not write its summary ends the run with what is true of the run directory."""
        run_dir = Path(self.cfg.run_dir)
        if learner.exitcode == 0 and (run_dir / "summary.json").exists():
            return
        if (run_dir / CHECKPOINT).exists():
            raise TrainingError(f"the learner exited with code {learner.exitcode}; its last checkpoint is in "
                                f"{run_dir}: continue with zenrl train --resume {run_dir}")
        raise TrainingError(f"the learner exited with code {learner.exitcode} before writing a checkpoint; "
                            f"there is nothing to resume in {run_dir}")


STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)  # SIGHUP: the terminal or ssh session closed


class StopRequested:
    """Becomes true on the first SIGTERM, SIGINT or SIGHUP, or when the supervising process is gone.

    The first signal asks for a clean stop: the run writes its checkpoint and summary. A second one
    does not interrupt that (it only says what is going on); a third raises KeyboardInterrupt, to force
    the way out. Handlers are installed only from the main thread, and ``restore`` puts the previous
    ones back (an in-process run in a notebook leaves the kernel's own)."""

    FORCE_AT = 3

    def __init__(self, supervisor_pid: int | None = None, received: tuple[str, ...] = ()):
        self.supervisor_pid = supervisor_pid
        self.signals: list[str] = list(received)
        self.gone = False
        self.previous = {}
        if threading.current_thread() is threading.main_thread():
            self.previous = {sig: signal.signal(sig, self._on_signal) for sig in STOP_SIGNALS}

    def _on_signal(self, signum, _frame) -> None:
        self.signals.append(signal.Signals(signum).name)
        if len(self.signals) >= self.FORCE_AT:
            raise KeyboardInterrupt(f"{self.FORCE_AT} signals")
        if len(self.signals) == self.FORCE_AT - 1:
            print(f"\nzenrl: {self.signals[-1]} again: still writing the checkpoint and summary; one more "
                  "abandons them", file=sys.stderr, flush=True)

    @property
    def signal(self) -> str | None:
        if self.signals:
            return self.signals[0]
        return "supervisor gone" if self.gone else None

    def restore(self) -> None:
        for sig, handler in self.previous.items():
            signal.signal(sig, handler)
        self.previous = {}

    def __bool__(self) -> bool:
        if self.supervisor_pid is not None and os.getppid() != self.supervisor_pid:
            self.gone = True
        return self.signal is not None


def learner_main(config: dict, listen: str, connect: str = "", resume: bool = False,
                 supervisor_pid: int | None = None, stop: StopRequested | None = None) -> dict:
    """A learner process: listens on ``listen``, learns until the budget, the solve or a stop request,
    then checkpoints, evaluates and writes the summary."""
    cfg = config_from_dict(config)
    torch.set_num_threads(cfg.torch_threads)
    algorithm = get_algorithm(cfg.algo)
    stop = stop if stop is not None else StopRequested(supervisor_pid)
    with open_hub(listen=[listen] if listen else [], connect=[connect] if connect else [],
                  config_file=cfg.zenoh_config or None) as session:
        config_pub = reliable_publisher(session, keys_for(cfg.run_id).config)
        encoded_config = encode_run_config(RunConfig(cfg.run_id, public_config(cfg)))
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
    return summary


# The learner's own connection settings: paths and endpoints on its machine, which mean nothing (or
# something else) on an actor's. Every role connects with its own.
CONNECTION_SETTINGS = ("zenoh_config", "listen")


def public_config(cfg: TrainConfig) -> dict:
    """The config the learner publishes for actors on other machines: everything but its connection settings."""
    return {**cfg.to_dict(), **{name: "" for name in CONNECTION_SETTINGS}}


def actor_main(config: dict, connect: str, actor_id: int, supervisor_pid: int | None = None,
               stop: StopRequested | None = None, zenoh_config: str | None = None) -> None:
    """An actor process: connects to the learner and acts until it says Stop (or the supervisor is gone).
    ``zenoh_config``: the actor's own Zenoh config file (default: the run's, for an actor on the
    learner's machine)."""
    cfg = config_from_dict(config)
    torch.set_num_threads(1)
    stop = stop if stop is not None else StopRequested(supervisor_pid)
    zenoh_config = cfg.zenoh_config if zenoh_config is None else zenoh_config
    with open_client([connect], config_file=zenoh_config or None) as session:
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
