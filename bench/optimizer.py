"""zenrl's Adam (algos/adam.py) against torch.optim.Adam(fused=True), and one torch thread against two:
one gradient step, side by side.

    python -m bench.optimizer [--rounds 7] [--steps 500]

A step is what a learner does per minibatch: zero the gradients, backward, clip the global norm, step
(``clip_and_step``), on the networks each learner builds with its defaults: a DQN update's loss (a
128x128 Q network at batch 128, Double-DQN target) and a policy-gradient and value loss of a PPO
minibatch (two 64x64 networks at 512 samples). Both optimizers step the same networks from the
same start; each round times ``--steps`` steps of each, the order alternating between rounds, on one
thread. The table gives the median milliseconds per step over rounds and the median of the per-round
ratios zenrl / torch.

A second table times zenrl's step at one torch thread and at two (``--torch-threads 2``, an intra-op
split of each step over both cores), interleaved the same way, with the ratio two / one: whether a
learner's gradient steps go faster on the second core, which a DQN actor leaves idle most of the time.
"""
from __future__ import annotations

import argparse
import os
import statistics
import time

import torch

from zenrl.actors.envs import env_info
from zenrl.algos import get_algorithm
from zenrl.algos.adam import Adam
from zenrl.algos.base import clip_and_step
from zenrl.algos.dqn import dqn_loss
from zenrl.algos.replay import Transitions


def dqn_case():
    cfg = get_algorithm("dqn").config()
    learner = get_algorithm("dqn").make_updater(cfg, env_info(cfg.env_id))
    g = torch.Generator().manual_seed(0)
    n = cfg.batch_size
    batch = Transitions(torch.randn(n, 6, generator=g), torch.randint(0, 3, (n,), generator=g), -torch.ones(n),
                        torch.randn(n, 6, generator=g), torch.zeros(n, dtype=torch.bool),
                        torch.full((n,), cfg.gamma ** cfg.n_step))
    params = list(learner.policy.parameters())

    def loss():
        return dqn_loss(learner.policy, learner.target, batch, cfg)["loss_q"]
    return params, loss, cfg.max_grad_norm


def ppo_case():
    cfg = get_algorithm("ppo").config()
    learner = get_algorithm("ppo").make_updater(cfg, env_info(cfg.env_id))
    g = torch.Generator().manual_seed(0)
    n = cfg.minibatch_size
    obs, actions, advantages = torch.randn(n, 6, generator=g), torch.randint(0, 3, (n,), generator=g), torch.randn(n)
    params = [*learner.policy.parameters(), *learner.critic.parameters()]

    def loss():
        logp = learner.policy.distribution(obs).log_prob(actions)
        return -(logp * advantages).mean() + 0.5 * learner.critic(obs).pow(2).mean()
    return params, loss, cfg.max_grad_norm


CASES = {"DQN update (128x128, batch 128)": dqn_case, "PPO minibatch (two 64x64, 512 samples)": ppo_case}
OPTIMIZERS = {"zenrl": lambda params: Adam(params, lr=1e-4),
              "torch": lambda params: torch.optim.Adam(params, lr=1e-4, fused=True)}


def interleaved(sides: dict, rounds: int, steps: int) -> dict[str, list[float]]:
    """Milliseconds per call of each side's step over ``steps`` calls, once per round, the order
    alternating; ``sides``: name -> (torch threads, step). Torch's threads are left at the last side's."""
    times = {side: [] for side in sides}
    for round_ in range(rounds):
        for side in list(sides)[:: 1 if round_ % 2 == 0 else -1]:
            threads, step = sides[side]
            torch.set_num_threads(threads)
            start = time.perf_counter()
            for _ in range(steps):
                step()
            times[side].append((time.perf_counter() - start) / steps * 1e3)
    return times


def stepper(optimizer, loss, params, max_norm: float):
    """One learner's gradient step (``clip_and_step``) of ``loss`` with ``optimizer``, as a call."""
    return lambda: clip_and_step(optimizer, loss(), params, max_norm)


def ratio(times: dict[str, list[float]], top: str, bottom: str) -> float:
    return statistics.median(a / b for a, b in zip(times[top], times[bottom]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--steps", type=int, default=500)
    args = parser.parse_args()
    optimizer_rows, thread_rows = [], []
    for name, case in CASES.items():
        params, loss, max_norm = case()
        steps = {side: stepper(make(params), loss, params, max_norm) for side, make in OPTIMIZERS.items()}
        torch.set_num_threads(1)
        for step in steps.values():  # warm-up: the first steps allocate the moments
            for _ in range(20):
                step()
        times = interleaved({side: (1, step) for side, step in steps.items()}, args.rounds, args.steps)
        optimizer_rows.append((name, statistics.median(times["torch"]), statistics.median(times["zenrl"]),
                               ratio(times, "zenrl", "torch")))
        threads = interleaved({"one": (1, steps["zenrl"]), "two": (2, steps["zenrl"])}, args.rounds, args.steps)
        thread_rows.append((name, statistics.median(threads["one"]), statistics.median(threads["two"]),
                            ratio(threads, "two", "one")))
    torch.set_num_threads(1)
    print(f"{'ms per gradient step, median of rounds':<44}{'torch':>8}{'zenrl':>8}{'zenrl/torch':>13}")
    for name, torch_ms, zenrl_ms, r in optimizer_rows:
        print(f"{name:<44}{torch_ms:>8.3f}{zenrl_ms:>8.3f}{r:>12.3f}x")
    print(f"({args.rounds} rounds of {args.steps} steps each, one thread)\n")
    print(f"{'zenrl, ms per gradient step, median of rounds':<48}{'1 thread':>10}{'2 threads':>11}{'2/1':>8}")
    for name, one_ms, two_ms, r in thread_rows:
        print(f"{name:<48}{one_ms:>10.3f}{two_ms:>11.3f}{r:>7.3f}x")
    load = " ".join(f"{x:.2f}" for x in os.getloadavg())
    print(f"({args.rounds} rounds of {args.steps} steps each; load average {load} at the end: two threads need "
          "both cores free)")


if __name__ == "__main__":
    main()
