"""Return and target computations, as pure functions of (T, B) tensors.

Conventions shared by all of them: index t is time, B is a batch of
environment segments. ``terminated[t]`` means s_{t+1} is terminal (its value is
0); ``truncated[t]`` means the time limit cut the episode after step t, so the
episode continues in principle and we bootstrap from ``next_values[t]``,
the value of the final observation. Either one ends the segment for the
purpose of accumulating returns, because the next row belongs to a new episode.
"""
from __future__ import annotations

import torch
from torch import Tensor


def gae(rewards: Tensor, values: Tensor, next_values: Tensor, terminated: Tensor, truncated: Tensor,
        gamma: float, lam: float) -> tuple[Tensor, Tensor]:
    """Generalised advantage estimation. Returns (advantages, value targets), each (T, B).

    ``next_values[t]`` is V(s_{t+1}); at a truncation it must be V(final obs), and
    for the last row it is V of the observation after the chunk.
    """
    not_terminal = 1.0 - terminated.float()
    continues = 1.0 - (terminated | truncated).float()
    deltas = rewards + gamma * next_values * not_terminal - values
    advantages = torch.zeros_like(rewards)
    running = torch.zeros_like(rewards[0])
    for t in reversed(range(rewards.shape[0])):
        running = deltas[t] + gamma * lam * continues[t] * running
        advantages[t] = running
    return advantages, advantages + values


def discounted_returns(rewards: Tensor, terminated: Tensor, truncated: Tensor, gamma: float,
                       truncation_values: Tensor | None = None) -> Tensor:
    """Monte Carlo returns G_t = r_t + gamma * G_{t+1} within each episode, (T, B).

    Segments must end at episode ends (REINFORCE assembles whole episodes). At a
    truncation the episode was cut, not finished: when ``truncation_values``
    (V of the final observation) are given they stand in for the missing tail;
    without a critic the tail is taken as 0.
    """
    ends = (terminated | truncated).float()
    tail_values = torch.zeros_like(rewards) if truncation_values is None else truncation_values
    cut = (truncated & ~terminated).float()
    returns = torch.zeros_like(rewards)
    running = torch.zeros_like(rewards[0])
    for t in reversed(range(rewards.shape[0])):
        running = rewards[t] + gamma * ((1.0 - ends[t]) * running + cut[t] * tail_values[t])
        returns[t] = running
    return returns


def n_step_targets(rewards: Tensor, next_values: Tensor, terminated: Tensor, truncated: Tensor,
                   gamma: float, n: int) -> Tensor:
    """n-step TD targets, (T, B): sum_{k<m} gamma^k r_{t+k} + gamma^m V(s_{t+m}),
    where m <= n stops early at an episode end or the end of the segment.
    A termination contributes no bootstrap; a truncation bootstraps from its final obs.
    n = 1 is TD(0): r_t + gamma * (1 - terminated_t) * V(s_{t+1}).
    """
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    steps = rewards.shape[0]
    not_terminal = 1.0 - terminated.float()
    ends = terminated | truncated
    targets = torch.empty_like(rewards)
    for t in range(steps):
        total = torch.zeros_like(rewards[0])
        discount = torch.ones_like(rewards[0])
        alive = torch.ones_like(rewards[0])  # 1 until this row's episode ends inside the window
        bootstrap = torch.zeros_like(rewards[0])
        for k in range(min(n, steps - t)):
            i = t + k
            total = total + alive * discount * rewards[i]
            discount = discount * gamma
            last = (k == min(n, steps - t) - 1)
            stop_here = ends[i].float() if not last else torch.ones_like(rewards[0])
            bootstrap = bootstrap + alive * stop_here * discount * not_terminal[i] * next_values[i]
            alive = alive * (1.0 - stop_here)
        targets[t] = total + bootstrap
    return targets


def normalise(x: Tensor, eps: float = 1e-8) -> Tensor:
    """Zero mean, unit standard deviation; a single element is returned centred."""
    if x.numel() < 2:
        return x - x.mean()
    return (x - x.mean()) / (x.std() + eps)


def truncated_importance_weights(logp_target: Tensor, logp_behaviour: Tensor, clip: float = 1.0) -> Tensor:
    """min(clip, pi(a|s) / mu(a|s)), as V-trace's rho-bar; exactly 1 when the policies agree.
    Treated as constants: no gradient flows through them."""
    return torch.exp(logp_target.detach() - logp_behaviour).clamp(max=clip)


def double_dqn_targets(rewards: Tensor, terminated: Tensor, next_q_online: Tensor, next_q_target: Tensor,
                       gamma: float) -> Tensor:
    """r + gamma * (1 - terminated) * Q_target(s', argmax_a Q_online(s', a)).

    A truncated transition is not terminal: its s' is the final observation and
    it bootstraps like any other step.
    """
    best = next_q_online.argmax(dim=1, keepdim=True)
    return rewards + gamma * (1.0 - terminated.float()) * next_q_target.gather(1, best).squeeze(1)
