"""Return and target computations, as pure functions of (T, B) tensors.

Conventions shared by all of them: index t is time, B is a batch of
environment segments. ``terminated[t]`` means s_{t+1} is terminal (its value is
0); ``truncated[t]`` means the time limit cut the episode after step t, so the
episode continues in principle and we bootstrap from ``next_values[t]``,
the value of the final observation. Either one ends the segment for the
purpose of accumulating returns, because the next row belongs to a new episode.
"""
from __future__ import annotations

from typing import NamedTuple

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


class NStep(NamedTuple):
    """Each step's n-step segment, (T, B) each: it ends at row ``last`` = t + m - 1, where m <= n
    stops early at an episode end or at the end of the chunk."""
    partial_return: Tensor  # sum_{k<m} gamma^k r_{t+k}
    last: Tensor  # int64: the row whose next state is the bootstrap state s_{t+m}
    discount: Tensor  # gamma^m
    terminal: Tensor  # bool: the segment ends in a termination, so it does not bootstrap


def n_step_segments(rewards: Tensor, terminated: Tensor, truncated: Tensor, gamma: float, n: int) -> NStep:
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    steps = rewards.shape[0]
    ends = terminated | truncated
    start = torch.arange(steps).view(-1, *([1] * (rewards.dim() - 1))).expand_as(rewards)
    partial = torch.zeros_like(rewards)
    discount = torch.ones_like(rewards)
    last = start.clone()
    open_ = torch.ones_like(ends)  # the segment has not met an episode end yet
    for k in range(n):
        row = (start + k).clamp(max=steps - 1)
        take = open_ & (start + k < steps)
        partial = partial + torch.where(take, discount * rewards.gather(0, row), 0.0)
        discount = torch.where(take, discount * gamma, discount)
        last = torch.where(take, row, last)
        open_ = take & ~ends.gather(0, row)
    return NStep(partial, last, discount, terminated.gather(0, last))


def n_step_targets(rewards: Tensor, next_values: Tensor, terminated: Tensor, truncated: Tensor,
                   gamma: float, n: int) -> Tensor:
    """n-step TD targets, (T, B): sum_{k<m} gamma^k r_{t+k} + gamma^m V(s_{t+m}), m as in
    ``n_step_segments``. A termination contributes no bootstrap; a truncation bootstraps from its
    final obs (``next_values`` at that row). n = 1 is TD(0): r_t + gamma * (1 - terminated_t) * V(s_{t+1}).
    """
    if n == 1:  # the same arithmetic as the general case, in the rewards' dtype, without building segments
        return rewards + torch.full_like(rewards, gamma) * (~terminated).float() * next_values
    seg = n_step_segments(rewards, terminated, truncated, gamma, n)
    return seg.partial_return + seg.discount * (~seg.terminal).float() * next_values.gather(0, seg.last)


def normalise(x: Tensor, eps: float = 1e-8) -> Tensor:
    """Zero mean, unit standard deviation; a single element is returned centred."""
    if x.numel() < 2:
        return x - x.mean()
    return (x - x.mean()) / (x.std() + eps)


def truncated_importance_weights(logp_target: Tensor, logp_behaviour: Tensor, clip: float = 1.0) -> Tensor:
    """min(clip, pi(a|s) / mu(a|s)), as V-trace's rho-bar; exactly 1 when the policies agree.
    Treated as constants: no gradient flows through them."""
    return torch.exp(logp_target.detach() - logp_behaviour).clamp(max=clip)


def double_dqn_targets(returns: Tensor, terminated: Tensor, next_q_online: Tensor, next_q_target: Tensor,
                       discount: float | Tensor) -> Tensor:
    """G + discount * (1 - terminated) * Q_target(s', argmax_a Q_online(s', a)).

    For a one-step transition G = r and discount = gamma; for an m-step one G is the
    discounted sum of its m rewards and discount = gamma^m. A truncated transition is
    not terminal: its s' is the final observation and it bootstraps like any other step.

    ``next_q_target`` is (B, A), or (B, A, ...) for more than one number per action (QR-DQN's
    quantiles of each action's return): the target is then (B, ...), each number of the chosen
    action's bootstrapped alike; ``next_q_online`` (B, A) chooses the action either way.
    """
    rest = next_q_target.shape[2:]
    best = next_q_online.argmax(dim=1).view(-1, 1, *(1,) * len(rest)).expand(-1, 1, *rest)
    chosen = next_q_target.gather(1, best).squeeze(1)

    def per_sample(x):  # (B,) against chosen's (B, ...)
        return x.view(-1, *(1,) * len(rest)) if isinstance(x, torch.Tensor) else x

    return per_sample(returns) + per_sample(discount) * (1.0 - per_sample(terminated).float()) * chosen
