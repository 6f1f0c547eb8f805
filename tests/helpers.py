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
        observations=rng.normal(size=(steps + 1, envs, 6)).astype(np.float32),
        actions=rng.integers(0, 3, size=(steps, envs)),
        rewards=-np.ones((steps, envs), dtype=np.float32),
        terminated=terminated, truncated=truncated,
        final_observations=rng.normal(size=(int(truncated.sum()), 6)).astype(np.float32),
        behaviour_logp=np.log(np.full((steps, envs), 1 / 3, dtype=np.float32)),
        episode_returns=np.array([-12.0, -500.0], dtype=np.float32),
        episode_lengths=np.array([12, 500], dtype=np.int64),
    )
    fields.update(overrides)
    return TrajectoryChunk(**fields)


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
