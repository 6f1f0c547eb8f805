"""zenrl's Adam (algos/adam.py) against torch.optim.Adam(fused=True): one gradient step, side by side.

    python -m bench.optimizer [--rounds 7] [--steps 500]

A step is what a learner does per minibatch: zero the gradients, backward, clip the global norm, step
(``clip_and_step``), on the networks each learner builds with its defaults: a DQN update's loss (a
128x128 Q network at batch 128, Double-DQN target) and a policy-gradient and value loss of a PPO
minibatch (two 64x64 networks at 512 samples). Both optimizers step the same networks from the
same start; each round times ``--steps`` steps of each, the order alternating between rounds, on one
thread. The table gives the median milliseconds per step over rounds and the median of the per-round
ratios zenrl / torch.
"""
from __future__ import annotations

import argparse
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--steps", type=int, default=500)
    args = parser.parse_args()
    torch.set_num_threads(1)
    rows = []
    for name, case in CASES.items():
        params, loss, max_norm = case()
        optimizers = {side: make(params) for side, make in OPTIMIZERS.items()}
        times = {side: [] for side in optimizers}
        for optimizer in optimizers.values():  # warm-up: the first steps allocate the moments
            for _ in range(20):
                clip_and_step(optimizer, loss(), params, max_norm)
        for round_ in range(args.rounds):
            for side in list(optimizers)[:: 1 if round_ % 2 == 0 else -1]:
                start = time.perf_counter()
                for _ in range(args.steps):
                    clip_and_step(optimizers[side], loss(), params, max_norm)
                times[side].append((time.perf_counter() - start) / args.steps * 1e3)
        ratio = statistics.median(z / t for z, t in zip(times["zenrl"], times["torch"]))
        rows.append((name, statistics.median(times["torch"]), statistics.median(times["zenrl"]), ratio))
    print(f"{'ms per gradient step, median of rounds':<44}{'torch':>8}{'zenrl':>8}{'zenrl/torch':>13}")
    for name, torch_ms, zenrl_ms, ratio in rows:
        print(f"{name:<44}{torch_ms:>8.3f}{zenrl_ms:>8.3f}{ratio:>12.3f}x")
    print(f"({args.rounds} rounds of {args.steps} steps each, one thread)")


if __name__ == "__main__":
    main()
