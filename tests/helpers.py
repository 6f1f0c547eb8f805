"""Small builders shared by the tests."""
from __future__ import annotations

import os
import socket
import time
from pathlib import Path

import numpy as np

from zenrl.protocol import ChunkLimits, TrajectoryChunk

RUN = "test-run"
LIMITS = ChunkLimits(RUN, obs_dim=6, num_actions=3)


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
        fields["episode_returns"], fields["episode_lengths"] = finished_episodes(
            fields["rewards"], fields["terminated"] | fields["truncated"])
    return TrajectoryChunk(**fields)


def finished_episodes(rewards: np.ndarray, done: np.ndarray, began_before: int = 10):
    """The (returns, lengths) an actor reports for the done cells, in (t, n) order: an env's first
    episode of the chunk began ``began_before`` steps before it (at -1 a step); later ones inside it."""
    returns, lengths = [], []
    last_done = np.full(done.shape[1], -1)
    for t, n in zip(*np.nonzero(done)):
        start = last_done[n] + 1
        before = began_before if last_done[n] < 0 else 0
        lengths.append(t - start + 1 + before)
        returns.append(float(rewards[start:t + 1, n].sum()) - before)
        last_done[n] = t
    return np.array(returns, dtype=np.float32), np.array(lengths, dtype=np.int64)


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


def survivors(pids: list[int], timeout_s: float) -> list[int]:
    """The processes of ``pids`` still running after waiting up to ``timeout_s`` for all to end."""
    deadline = time.monotonic() + timeout_s
    while (running := [pid for pid in pids if alive(pid)]) and time.monotonic() < deadline:
        time.sleep(0.2)
    return running
