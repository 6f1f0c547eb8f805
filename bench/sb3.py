"""zenrl against Stable-Baselines3 on Acrobot-v1, side by side on the same seeds.

    python -m bench.sb3 --sb3-python SB3_VENV/bin/python [--pairs ppo,ac,dqn,qrdqn] [--seeds 10-19]
                        [--whole-budget] [--out bench/sb3] [--timeout 3600]

SB3 runs in an install of its own (``--sb3-python``: a venv with ``pip install torch==2.13.0
stable-baselines3 sb3-contrib``; sb3-contrib holds QR-DQN, and without it ``--pairs`` must leave
out qrdqn), so zenrl's venv needs nothing more. Each pair is a zenrl algorithm with every
setting at its default (``zenrl train --algo A --seed S``, processes mode) and its SB3 counterpart
with the hyperparameters that rl-baselines3-zoo tuned for Acrobot-v1 (``ZOO`` below): PPO with PPO,
the actor-critic with A2C, DQN with DQN, QR-DQN with sb3-contrib's QR-DQN. REINFORCE has no SB3
counterpart. SB3 uses as many torch
threads as it finds (its default), zenrl its own default.

Both sides are measured the same way: "solved" is the mean of the last 100 training episodes
reaching -100; by default each run stops there (zenrl's ``--stop-when-solved``, an SB3 callback),
or trains its whole default budget with ``--whole-budget``; then its greedy policy is evaluated over
100 fresh episodes. Wall seconds to solve count from the start of training; "command s" is the whole
command, start-up and evaluation included. Runs go one at a time, the two sides interleaved seed by
seed (zenrl first on even seeds, SB3 first on odd ones). For each pair the report gives both sides'
medians over seeds and, paired by seed, the median difference zenrl - SB3 of the greedy evaluation
with its bootstrap 95% interval. Every run's result is kept in OUT/runs/: rerun with the same
``--out`` to finish a stopped benchmark. Writes OUT/table.md and OUT/runs.csv.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd

from bench.ab import train_summary
from bench.quality import median_difference
from zenrl.launch.grid_tables import markdown_table, text_table, whole
from zenrl.launch.seeds import SEEDS_HELP, parse_seeds

# zenrl algorithm -> (SB3 class, its rl-baselines3-zoo hyperparameters for Acrobot-v1)
ZOO = {
    "ppo": ("PPO", {"n_envs": 16, "normalize": True, "n_timesteps": 1_000_000,
                    "kwargs": {"n_steps": 256, "gae_lambda": 0.94, "gamma": 0.99, "n_epochs": 4, "ent_coef": 0.0}}),
    "ac": ("A2C", {"n_envs": 16, "normalize": True, "n_timesteps": 500_000, "kwargs": {"ent_coef": 0.0}}),
    "dqn": ("DQN", {"n_envs": 1, "normalize": False, "n_timesteps": 100_000,
                    "kwargs": {"learning_rate": 6.3e-4, "batch_size": 128, "buffer_size": 50_000,
                               "learning_starts": 0, "gamma": 0.99, "target_update_interval": 250,
                               "train_freq": 4, "gradient_steps": -1, "exploration_fraction": 0.12,
                               "exploration_final_eps": 0.1, "policy_kwargs": {"net_arch": [256, 256]}}}),
    "qrdqn": ("QRDQN", {"module": "sb3_contrib", "n_envs": 1, "normalize": False, "n_timesteps": 100_000,
                        "kwargs": {"learning_rate": 6.3e-4, "batch_size": 128, "buffer_size": 50_000,
                                   "learning_starts": 0, "gamma": 0.99, "target_update_interval": 250,
                                   "train_freq": 4, "gradient_steps": -1, "exploration_fraction": 0.12,
                                   "exploration_final_eps": 0.1,
                                   "policy_kwargs": {"net_arch": [256, 256], "n_quantiles": 25}}}),
}
SB3_MODULE = "stable_baselines3"  # where a ZOO class is, unless its entry names a "module"
EVAL_EPISODES = 100
EVAL_SEED = 1_000_000  # the evaluation episodes' seeds start here, apart from any training seed

# One SB3 run, in the SB3 install: its argument is a JSON object, its last line of output one too
SB3_RUN = r'''
import importlib, json, sys, time
from collections import deque
import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecNormalize

a = json.loads(sys.argv[1])
zoo = a["zoo"]
env = make_vec_env("Acrobot-v1", n_envs=zoo["n_envs"], seed=a["seed"])
if zoo["normalize"]:
    env = VecNormalize(env, gamma=zoo["kwargs"].get("gamma", 0.99))
model = getattr(importlib.import_module(a["module"]), a["cls"])("MlpPolicy", env, seed=a["seed"], verbose=0,
                                                               **zoo["kwargs"])


class Solved(BaseCallback):
    def __init__(self):
        super().__init__()
        self.returns, self.steps, self.wall_s, self.started = deque(maxlen=100), None, None, time.monotonic()

    def _on_step(self):
        self.returns.extend(info["episode"]["r"] for info in self.locals["infos"] if "episode" in info)
        if self.steps is None and len(self.returns) == 100 and np.mean(self.returns) >= -100:
            self.steps, self.wall_s = self.num_timesteps, time.monotonic() - self.started
            return not a["stop_when_solved"]
        return True


solved = Solved()
model.learn(total_timesteps=zoo["n_timesteps"], callback=solved)
train_wall_s = time.monotonic() - solved.started
single = gym.make("Acrobot-v1")
returns = []
for episode in range(a["eval_episodes"]):
    obs, _ = single.reset(seed=a["eval_seed"] + episode)
    total, done = 0.0, False
    while not done:
        action, _ = model.predict(env.normalize_obs(obs) if zoo["normalize"] else obs, deterministic=True)
        obs, reward, terminated, truncated, _ = single.step(int(action))
        total, done = total + reward, terminated or truncated
    returns.append(total)
print(json.dumps({"solved": solved.steps is not None, "solved_env_steps": solved.steps,
                  "solved_wall_s": solved.wall_s, "env_steps": model.num_timesteps, "wall_s": train_wall_s,
                  "eval_mean": float(np.mean(returns)), "eval_std": float(np.std(returns))}))
'''


def missing_modules(python: str, pairs: list[str]) -> list[str]:
    """The modules the SB3 side of ``pairs`` imports that ``python`` cannot, checked before any run."""
    modules = sorted({ZOO[algo][1].get("module", SB3_MODULE) for algo in pairs})
    return [m for m in modules if not imports(python, m)]


def imports(python: str, module: str, timeout_s: float = 120.0) -> bool:
    try:
        done = subprocess.run([python, "-c", f"import {module}"], capture_output=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        raise SystemExit(f"bench/sb3.py: {python} did not import {module} within {timeout_s:.0f} s") from None
    return done.returncode == 0


def sb3_run(python: str, algo: str, seed: int, stop_when_solved: bool, timeout_s: float) -> dict:
    cls, zoo = ZOO[algo]
    spec = {"cls": cls, "module": zoo.get("module", SB3_MODULE), "zoo": zoo, "seed": seed,
            "stop_when_solved": stop_when_solved, "eval_episodes": EVAL_EPISODES, "eval_seed": EVAL_SEED}
    done = subprocess.run([python, "-c", SB3_RUN, json.dumps(spec)], capture_output=True, text=True,
                          timeout=timeout_s)
    if done.returncode != 0:
        raise RuntimeError(f"SB3 {cls} seed {seed} exited {done.returncode}: {done.stderr[-2000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def zenrl_run(algo: str, seed: int, stop_when_solved: bool, timeout_s: float) -> dict:
    flags = ["--algo", algo, "--seed", str(seed), "--eval-episodes", str(EVAL_EPISODES)]
    flags += ["--stop-when-solved"] if stop_when_solved else []
    with tempfile.TemporaryDirectory(prefix="zenrl-sb3-") as tmp:
        return train_summary(sys.executable, flags, Path(tmp) / "run", timeout_s)


def measured(side: str, algo: str, seed: int, args: argparse.Namespace) -> dict:
    """One run's result, from OUT/runs if it is there (a benchmark stopped and rerun), else run now."""
    path = args.out / "runs" / f"{algo}-{side}-seed{seed}.json"
    if path.exists():
        return json.loads(path.read_text())
    print(f"  {side:5s} {algo:4s} seed {seed} ...", end="", flush=True)
    started = time.monotonic()
    summary = (zenrl_run(algo, seed, not args.whole_budget, args.timeout) if side == "zenrl" else
               sb3_run(args.sb3_python, algo, seed, not args.whole_budget, args.timeout))
    result = {key: summary.get(key) for key in ("solved", "solved_env_steps", "solved_wall_s", "env_steps",
                                                "eval_mean", "eval_std")}
    result |= {"side": side, "algo": algo, "seed": seed, "command_s": time.monotonic() - started}
    print(f" {result['command_s']:.1f} s, eval {result['eval_mean']:.1f}", flush=True)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result) + "\n")
    return result


def pair_row(algo: str, runs: pd.DataFrame) -> dict:
    zen, sb3 = (runs[(runs.algo == algo) & (runs.side == side)].set_index("seed") for side in ("zenrl", "sb3"))
    both = list(zen.index.intersection(sb3.index))
    gap = median_difference((zen.loc[both, "eval_mean"] - sb3.loc[both, "eval_mean"]).tolist())
    row = {"zenrl / SB3": f"{algo} / {ZOO[algo][0]}", "seeds": len(both)}
    for name, side in (("zenrl", zen), ("SB3", sb3)):
        solved = side.loc[both][side.loc[both, "solved"].astype(bool)]
        row[f"solved, {name}"] = f"{len(solved)}/{len(both)}"
        row[f"env steps to solve, {name}"] = whole(solved["solved_env_steps"].median()) if len(solved) else None
        row[f"wall s to solve, {name}"] = solved["solved_wall_s"].median() if len(solved) else None
        row[f"command s, {name}"] = side.loc[both, "command_s"].median()
        row[f"eval, {name}"] = side.loc[both, "eval_mean"].median()
    row["eval zenrl - SB3 [95%]"] = interval(gap)
    solved = [seed for seed in both if zen.loc[seed, "solved"] and sb3.loc[seed, "solved"]]
    row["wall s to solve zenrl - SB3 [95%]"] = interval(median_difference(
        (zen.loc[solved, "solved_wall_s"] - sb3.loc[solved, "solved_wall_s"]).tolist()))
    return row


def interval(difference) -> str | None:
    """A median difference with its bootstrap interval, as the report prints it."""
    if not difference.n:
        return None
    return f"{difference.median:+.1f} [{difference.low:+.1f}, {difference.high:+.1f}]"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sb3-python", required=True, help="python of an install with stable-baselines3")
    parser.add_argument("--pairs", default="ppo,ac,dqn,qrdqn", help=f"zenrl algorithms, of {', '.join(ZOO)}")
    parser.add_argument("--seeds", default="10-19", type=parse_seeds, help=SEEDS_HELP)
    parser.add_argument("--whole-budget", action="store_true",
                        help="train each side's whole default budget instead of stopping at the first solve")
    parser.add_argument("--out", type=Path, default=Path("bench/sb3"))
    parser.add_argument("--timeout", type=float, default=3600.0, help="seconds one run may take")
    args = parser.parse_args()
    pairs = args.pairs.split(",")
    if unknown := [p for p in pairs if p not in ZOO]:
        parser.error(f"--pairs: {', '.join(unknown)} has no SB3 counterpart here (there are {', '.join(ZOO)})")
    if not os.access(args.sb3_python, os.X_OK):
        parser.error(f"--sb3-python {args.sb3_python}: not an executable")
    if missing := missing_modules(args.sb3_python, pairs):
        parser.error(f"--sb3-python {args.sb3_python} cannot import {', '.join(missing)}, which --pairs "
                     f"{args.pairs} needs (pip install {' '.join(m.replace('_', '-') for m in missing)} there)")
    results = []
    for algo in pairs:
        for seed in args.seeds:
            sides = ("zenrl", "sb3") if seed % 2 == 0 else ("sb3", "zenrl")
            results += [measured(side, algo, seed, args) for side in sides]
    runs = pd.DataFrame(results)
    args.out.mkdir(parents=True, exist_ok=True)
    runs.to_csv(args.out / "runs.csv", index=False)
    table = pd.DataFrame([pair_row(algo, runs) for algo in pairs])
    (args.out / "table.md").write_text(markdown_table(table))
    print(text_table(table))


if __name__ == "__main__":
    main()
