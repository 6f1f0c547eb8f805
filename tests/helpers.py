"""Small builders shared by the tests."""
from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, NamedTuple

import numpy as np

from zenrl import protocol
from zenrl.actors.envs import env_info
from zenrl.algos import get_algorithm
from zenrl.algos.config import actor_limits
from zenrl.launch.rundir import prepare
from zenrl.protocol import ChunkLimits, TrajectoryChunk

if TYPE_CHECKING:
    from zenrl.actors.actor import Actor
    from zenrl.algos import TrainConfig
    from zenrl.learner.learner import LearnerLoop

RUN = "test-run"
LIMITS = ChunkLimits(RUN, obs_dim=6, num_actions=3)
ACROBOT = env_info("Acrobot-v1")  # what a learner of the chunks make_chunk builds is told of its env
# A `zenrl train` that takes seconds: in-process, a few thousand steps, one evaluation episode, no progress
TINY_FLAGS = ["--mode", "inprocess", "--steps", "4096", "--eval-episodes", "1", "--progress-every", "0"]


def make_chunk(steps: int = 4, envs: int = 3, seed: int = 0, truncate_at: tuple[int, int] | None = (1, 2),
               terminate_at: tuple[int, int] | None = (2, 0), **overrides) -> TrajectoryChunk:
    rng = np.random.default_rng(seed)
    truncated = np.zeros((steps, envs), dtype=bool)
    terminated = np.zeros((steps, envs), dtype=bool)
    if truncate_at:
        truncated[truncate_at] = True
    if terminate_at:
        terminated[terminate_at] = True
    fields = dict(
        run_id=RUN, actor_id=1, seq=7, policy_version=3,
        # inside Acrobot's observation space (cos and sin in [-1, 1]), which learners of Acrobot check
        observations=rng.uniform(-1, 1, size=(steps + 1, envs, 6)).astype(np.float32),
        actions=rng.integers(0, 3, size=(steps, envs)),
        rewards=-np.ones((steps, envs), dtype=np.float32),
        terminated=terminated, truncated=truncated,
        final_observations=rng.uniform(-1, 1, size=(int(truncated.sum()), 6)).astype(np.float32),
        behaviour_logp=np.log(np.full((steps, envs), 1 / 3, dtype=np.float32)),
    )
    fields.update(overrides)
    if "episode_returns" not in fields:  # the episodes of the done cells, as an actor reports them
        began_before = np.asarray(fields["episode_steps"]) if "episode_steps" in fields else 10
        fields["episode_returns"], fields["episode_lengths"] = finished_episodes(
            fields["rewards"], fields["terminated"] | fields["truncated"], began_before)
    if "episode_steps" not in fields:
        fields["episode_steps"] = carried_over_steps(fields)
    return TrajectoryChunk(**fields)


def carried_over_steps(fields: dict) -> np.ndarray:
    """(N,) episode_steps that agree with a chunk's episodes: an env's first episode to end here, at step
    t with length L, had taken L - t - 1 steps before the chunk; an env with none ending here, 0."""
    done = np.asarray(fields["terminated"]) | np.asarray(fields["truncated"])
    steps = np.zeros(done.shape[1], dtype=np.int64)
    seen = set()
    for (t, n), length in zip(np.argwhere(done), np.asarray(fields["episode_lengths"]).tolist()):
        if n not in seen:
            steps[n] = max(0, int(length) - int(t) - 1)
            seen.add(n)
    return steps


def finished_episodes(rewards: np.ndarray, done: np.ndarray, began_before: int | np.ndarray = 10):
    """The (returns, lengths) an actor reports for the done cells, in (t, n) order: an env's first
    episode of the chunk began ``began_before`` steps before it (per env, or one number for all; at -1
    a step); later ones inside it."""
    returns, lengths = [], []
    last_done = np.full(done.shape[1], -1)
    began_before = np.broadcast_to(np.asarray(began_before), (done.shape[1],))
    for t, n in zip(*np.nonzero(done)):
        start = last_done[n] + 1
        before = int(began_before[n]) if last_done[n] < 0 else 0
        lengths.append(t - start + 1 + before)
        returns.append(float(rewards[start:t + 1, n].sum()) - before)
        last_done[n] = t
    return np.array(returns, dtype=np.float32), np.array(lengths, dtype=np.int64)


class Codec(NamedTuple):
    """A message kind: a valid message of it, its encoder, and its decoder as a test of run RUN calls it."""

    sample: Any
    encode: Callable[[Any], bytes]
    decode: Callable[[bytes], Any]


WEIGHT_SHAPES = {"w": (2, 3), "b": (2,)}  # of CODECS["weights"]: the network its decoder checks against
# Every kind of message, by name: chunks within LIMITS, weights of WEIGHT_SHAPES, run configs within what
# an actor accepts
CODECS = {
    "chunk": Codec(make_chunk(), protocol.encode_chunk, lambda p: protocol.decode_chunk(p, LIMITS)),
    "weights": Codec(protocol.Weights(RUN, 5, 100, {"w": np.ones((2, 3), np.float32), "b": np.zeros(2, np.float32)}),
                     protocol.encode_weights, lambda p: protocol.decode_weights(p, RUN, WEIGHT_SHAPES)),
    "metrics": Codec(protocol.Metrics(RUN, "actor", "0", "host", 1, 2.0, {"x": 1.0}), protocol.encode_metrics,
                     lambda p: protocol.decode_metrics(p, RUN)),
    "progress": Codec(protocol.Progress(RUN, 3, 99, {0: 4, 1: 2}, {0: 5, 1: 2}), protocol.encode_progress,
                      lambda p: protocol.decode_progress(p, RUN)),
    "config": Codec(protocol.RunConfig(RUN, {"algo": "ppo", "seed": 0}), protocol.encode_run_config,
                    lambda p: protocol.decode_run_config(p, RUN, actor_limits())),
    "stop": Codec(protocol.Stop(RUN, "done"), protocol.encode_stop, lambda p: protocol.decode_stop(p, RUN)),
}


def free_endpoint() -> str:
    """A loopback TCP endpoint on a port nobody listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def alive(pid: int) -> bool:
    """Whether process ``pid`` still runs (a zombie, exited but not reaped, does not)."""
    try:
        os.kill(pid, 0)
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except (ProcessLookupError, FileNotFoundError):
        return False


def children_by_role(supervisor: int) -> dict[str, int]:
    """The pids of the supervisor's learner and actor interpreters, by role."""
    roles = {}
    for pid in (int(p) for p in os.listdir("/proc") if p.isdigit()):
        try:
            stat = Path(f"/proc/{pid}/stat").read_text()
            cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        # zenrl train starts each role's interpreter as "zenrl.launch.child --warm ROLE"
        if int(stat.rsplit(")", 1)[1].split()[1]) == supervisor:
            roles.update({role: pid for role in ("learner", "actor") if role.encode() in cmdline})
    return roles


def survivors(pids: list[int], timeout_s: float) -> list[int]:
    """The processes of ``pids`` still running after waiting up to ``timeout_s`` for all to end."""
    deadline = time.monotonic() + timeout_s
    while (running := [pid for pid in pids if alive(pid)]) and time.monotonic() < deadline:
        time.sleep(0.2)
    return running


def race(calls, refusal: type[Exception], timeout_s: float = 60.0) -> list:
    """Each of ``calls`` in its own thread, released at the same instant: what each returned, or the text
    of the ``refusal`` it raised, in the order they finished."""
    import threading
    barrier = threading.Barrier(len(calls))
    outcomes = []

    def run(call) -> None:
        barrier.wait()
        try:
            outcomes.append(call())
        except refusal as exc:
            outcomes.append(str(exc))

    threads = [threading.Thread(target=run, args=(call,)) for call in calls]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=timeout_s)
    return outcomes


def metrics_every(monkeypatch, seconds: float) -> None:
    """In-process roles publish their metrics every ``seconds`` (instead of every second), so that a run
    of a second or two sends many records."""
    monkeypatch.setattr("zenrl.learner.learner.METRICS_S", seconds)
    monkeypatch.setattr("zenrl.actors.actor.METRICS_EVERY_S", seconds)


# How long a test waits for an event (a message to arrive, a chunk to be handled) before it fails naming
# what went missing: the wait ends as soon as the event happens, so only a broken run ever takes this
# long, and a busy machine never fails it
EVENT_S = 60.0


def small_config(tmp_path, algo="ppo", **overrides):
    """A prepared in-process config of ``algo`` in ``tmp_path``: 4 envs, 8-step chunks, run id loop-test."""
    settings = dict(mode="inprocess", run_dir=str(tmp_path), run_id="loop-test", progress_every=0, envs_per_actor=4,
                    chunk_steps=8, eval_episodes=2)
    cfg = get_algorithm(algo).config(**{**settings, **overrides})
    return prepare(cfg)


def actor_and_learner(tmp_path, session, clock=time.monotonic, **overrides) -> tuple[TrainConfig, Actor, LearnerLoop]:
    """PPO's actor 0 of 1 and its learner on ``session``, of ``small_config(tmp_path, **overrides)``: the
    actor made first, so that the learner's first weights reach it. ``clock``: the learner's."""
    from zenrl.actors.actor import Actor
    from zenrl.learner.learner import LearnerLoop
    cfg = small_config(tmp_path, **overrides)
    algorithm = get_algorithm("ppo")
    actor = Actor(cfg, algorithm, session, 0, 1)
    return cfg, actor, LearnerLoop(cfg, algorithm, session, tmp_path, clock=clock)


def policy_arrays(learner: LearnerLoop) -> dict[str, np.ndarray]:
    """The learner's policy weights as a Weights message carries them: copies, which a test may change."""
    return {k: v.numpy().copy() for k, v in learner.updater.policy.state_dict().items()}


def until(condition, timeout_s: float = EVENT_S, between=lambda: None) -> bool:
    """Zenoh delivers on its own threads, even within one session: wait for what was sent."""
    deadline = time.monotonic() + timeout_s
    while not condition() and time.monotonic() < deadline:
        between()
        time.sleep(0.001)
    return condition()


def heartbeats(learner: LearnerLoop, actor: Actor) -> None:
    """One round of messages without acting: the learner re-sends weights and Progress when due."""
    learner.poll(max_wait_s=0.05)
    actor.poll_learner()


def train_until(actor: Actor, learner: LearnerLoop, condition, timeout_s: float = EVENT_S) -> bool:
    """Run one actor and one learner as a processes-mode pair would, until ``condition()``."""
    def step():
        if actor.has_credit():
            actor.run_chunk()
        learner.poll(max_wait_s=0.01)
        actor.poll_learner()
    return until(condition, timeout_s, between=step)


class FakeClock:
    """A clock for code that takes one (``LearnerLoop(clock=...)``): it moves only when told to."""

    def __init__(self, start: float = 1000.0):
        self.now = start

    def __call__(self) -> float:
        return self.now

    def advance(self, seconds: float) -> None:
        self.now += seconds


def sessions_opened(monkeypatch) -> list:
    """From now on, every Zenoh session a test's code opens is noted here and fails to open: a check
    that something is refused before it connects, on any machine, however slow."""
    import zenoh
    opened = []

    def refuse(config):
        opened.append(config)
        raise zenoh.ZError("the test allows no session here")
    monkeypatch.setattr(zenoh, "open", refuse)
    return opened


@contextmanager
def training_and_its_record(run_dir: Path, recorded: Path, train_flags: list[str]):
    """A ``zenrl train`` process with ``train_flags`` into ``run_dir`` and, once its learner listens, a
    ``zenrl record RUN_DIR --tensorboard recorded`` of it: (training, record), both killed at the end if
    they still run."""
    training = subprocess.Popen([sys.executable, "-m", "zenrl", "train", *train_flags, "--run-dir", str(run_dir)],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    record = None
    try:
        deadline = time.monotonic() + 120
        while not (run_dir / "endpoint.txt").exists() and training.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert (run_dir / "endpoint.txt").exists(), "the learner never listened"
        record = subprocess.Popen([sys.executable, "-m", "zenrl", "record", str(run_dir), "--tensorboard",
                                   str(recorded), "--duration", "240"], stderr=subprocess.PIPE, text=True)
        yield training, record
    finally:
        for process in (training, record):
            if process is not None and process.poll() is None:
                process.kill()
