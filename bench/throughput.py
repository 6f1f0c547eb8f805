"""Environment and training throughput, measured side by side in one run.

    python -m bench.throughput [--repeats 5] [--seconds 1.0] [--train-steps 1000000]

Every row is the median of ``--repeats`` measurements taken in interleaved rounds
(so machine noise hits all rows alike) and is reported as a ratio to Gymnasium's
single Acrobot-v1 env measured in the same rounds. Env rows and the actor row run
on one core (torch and BLAS limited to one thread); training rows use the defaults
(two cores in processes mode).
"""
from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import gymnasium as gym
import numpy as np
import torch

from zenrl.actors.acrobot import AcrobotVectorEnv
from zenrl.actors.actor import Actor
from zenrl.algos import get_algorithm
from zenrl.protocol import Weights, encode_weights, keys_for
from zenrl.protocol.session import open_session, pull_subscriber, reliable_publisher


def steps_per_s(step, batch: int, seconds: float) -> float:
    """Env steps per second of calling ``step()`` (``batch`` env steps each) for ~``seconds``."""
    step()
    count, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds:
        for _ in range(10):
            step()
        count += 10
    return count * batch / elapsed


def gym_single(seconds: float) -> float:
    env = gym.make("Acrobot-v1")
    env.reset(seed=0)
    actions = iter(np.random.default_rng(0).integers(0, 3, 10_000_000).tolist())

    def step():
        _, _, terminated, truncated, _ = env.step(next(actions))
        if terminated or truncated:
            env.reset()
    return steps_per_s(step, 1, seconds)


def gym_sync(n: int, seconds: float) -> float:
    env = gym.make_vec("Acrobot-v1", num_envs=n, vectorization_mode="sync")
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    return steps_per_s(lambda: env.step(rng.integers(0, 3, n)), n, seconds)


def zenrl_vector(n: int, seconds: float) -> float:
    env = AcrobotVectorEnv(n)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.integers(0, 3, (64, n))
    i = iter(range(1 << 62))
    return steps_per_s(lambda: env.step(actions[next(i) % 64]), n, seconds)


def envpool_acrobot(n: int, seconds: float) -> float | None:
    try:
        import envpool
    except ImportError:
        return None
    env = envpool.make_gymnasium("Acrobot-v1", num_envs=n, num_threads=1)
    env.reset()
    rng = np.random.default_rng(0)
    return steps_per_s(lambda: env.step(rng.integers(0, 3, n)), n, seconds)


def actor_publishing(envs: int, seconds: float) -> float:
    """An actor with the default PPO policy over ``envs`` environments: batched inference, stepping,
    chunk encoding, publishing to a subscriber on the same session that drains every chunk."""
    algorithm = get_algorithm("ppo")
    cfg = algorithm.config(run_id="bench", progress_every=0, envs_per_actor=envs)
    with open_session() as session:
        sink = pull_subscriber(session, keys_for(cfg.run_id).all_traj, 1024)
        actor = Actor(cfg, algorithm, session, 0, 1)
        weights = {k: v.numpy() for k, v in actor.policy.state_dict().items()}
        reliable_publisher(session, keys_for(cfg.run_id).weights).put(
            encode_weights(Weights(cfg.run_id, 0, 0, weights)))
        actor.wait_for_weights(timeout_s=5.0)
        actor.credit.window = 1 << 40  # no learner here to grant credit; the bench measures the actor alone

        def chunk():
            actor.run_chunk()
            while sink.try_recv() is not None:
                pass
        return steps_per_s(chunk, cfg.chunk_steps * cfg.envs_per_actor, seconds)


def training(mode: str, steps: int) -> float:
    from zenrl.launch.train import train
    cfg = get_algorithm("ppo").config(mode=mode, steps=steps, eval_episodes=0, progress_every=0,
                                      run_dir=tempfile.mkdtemp(prefix=f"zenrl-bench-{mode}-"))
    summary = train(cfg)
    return summary["env_steps_per_s"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seconds", type=float, default=1.0, help="per env measurement")
    parser.add_argument("--train-steps", type=int, default=1_000_000,
                        help="per training measurement (process start-up is inside the timing)")
    parser.add_argument("--train-repeats", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)

    rows: dict[str, list[float]] = {}
    one_core = [
        ("Gymnasium Acrobot-v1, single env", lambda: gym_single(args.seconds)),
        ("Gymnasium SyncVectorEnv, 16 envs", lambda: gym_sync(16, args.seconds)),
        *[(f"zenrl AcrobotVectorEnv, {n} envs", lambda n=n: zenrl_vector(n, args.seconds))
          for n in (16, 64, 256, 1024)],
        ("EnvPool Acrobot-v1, 256 envs, 1 thread", lambda: envpool_acrobot(256, args.seconds)),
        *[(f"zenrl actor: PPO policy + chunk publishing, {n} envs", lambda n=n: actor_publishing(n, args.seconds))
          for n in (32, 256)],
    ]
    for _ in range(args.repeats):
        for name, measure in one_core:
            value = measure()
            if value is not None:
                rows.setdefault(name, []).append(value)
    for _ in range(args.train_repeats):
        for mode in ("inprocess", "processes"):
            rows.setdefault(f"PPO training end to end, {mode} (defaults)", []).append(
                training(mode, args.train_steps))

    base = statistics.median(rows["Gymnasium Acrobot-v1, single env"])
    print(f"\n{'what':<58} {'steps/s (median)':>17} {'x single env':>13} {'n':>3}")
    print("-" * 94)
    for name, values in rows.items():
        median = statistics.median(values)
        print(f"{name:<58} {median:>17,.0f} {median / base:>12.1f}x {len(values):>3}")
    if "EnvPool Acrobot-v1, 256 envs, 1 thread" not in rows:
        print("(EnvPool is not installed; its row is left out)")


if __name__ == "__main__":
    main()
