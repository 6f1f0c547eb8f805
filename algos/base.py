"""What the algorithms' two halves share: checkpointed parts, annealed rates, the
clipped gradient step.

An algorithm is a config (a ``TrainConfig`` subclass with its hyperparameters and defaults, in a module
of its own that imports no torch) and a module that defines

* an acting half, ``Policy``: the ``nn.Module`` whose weights are broadcast and
  with which actors choose actions, and
* a learning half, ``Updater``: what the learner process feeds chunks to and asks for updates,

and registers them in an ``Algorithm`` record. The learner process drives the learning half like this::

    updater = algorithm.make_updater(cfg, env)   # env: the EnvInfo of cfg.env_id
    for chunk in chunks:                  # validated TrajectoryChunks from any actor
        updater.observe(chunk, version)
        while updater.ready():
            metrics = updater.update()    # {"loss_...": ..., "entropy": ...}
            if updater.weights_due:
                publish(updater.policy.state_dict())

and an actor drives the acting half like this::

    policy = algorithm.make_policy(cfg, env.obs_dim, env.num_actions)
    policy.load_state_dict(weights)       # whenever newer weights arrive
    actions, logp = policy.act(obs, env_steps)

The record itself (``Algorithm``), ``EnvInfo`` and the two halves' protocols (``Policy``, ``Updater``)
are in algorithm.py, which imports no torch, as the configs do not; the ``nn.Module`` classes the
algorithms share are in networks.py.
"""
from __future__ import annotations

import math
from typing import Callable

import torch
from torch import Tensor

from zenrl.protocol import TrajectoryChunk

from .adam import Adam
from .algorithm import steps_per_batch
from .rollout import RolloutCollector
from .schedules import annealed


class ChunkBatchLearning:
    """``start_batches``, ``observe``, ``ready`` and ``holding`` of updaters that update on batches of whole
    chunks (PPO, actor-critic): they keep their chunks in ``self.rollouts``, a RolloutCollector, and their
    critic in ``self.critic``, a ValueNet. Every chunk's rewards, in the order each stream's chunks
    arrive, go to the critic's return scale where it has one (``--value-norm returns``), whether a batch
    keeps the chunk or not."""

    def start_batches(self, cfg) -> None:
        """The collector of ``cfg``'s batches (``steps_per_batch`` env steps of whole chunks), and the
        counters an updater starts from."""
        self.rollouts = RolloutCollector(steps_per_batch(cfg), cfg.max_policy_lag, cfg.chunk_steps)
        self.weights_due = False
        self.skipped_updates = 0  # gradient steps whose loss or gradient was not finite
        self.env_steps_learned = 0  # in the batches of every update so far: what --anneal-lr counts

    def observe(self, chunk: TrajectoryChunk, version: int) -> int:
        if self.critic.return_scale is not None:
            self.critic.return_scale.observe(chunk)
        return self.rollouts.add(chunk, version)

    def ready(self, stalled: bool = False) -> bool:
        return self.rollouts.ready(stalled)

    @property
    def holding(self) -> int:
        return len(self.rollouts.chunks)


def as_floats(values: dict[str, Tensor]) -> dict[str, float]:
    """Named 0-d tensors (an update's losses and statistics) as Python floats, read out of torch in one
    call rather than an ``.item()`` apiece: the same numbers."""
    return dict(zip(values, torch.stack([value.detach() for value in values.values()]).tolist()))


class StepMeans:
    """The means of named 0-d tensors over an update's gradient steps, read out of torch once, when the
    update ends, rather than an ``.item()`` per name and step; each name's values are summed as floats in
    the order of the steps, so the means are the same numbers::

        means = StepMeans()
        means.add(losses)        # each step taken
        metrics = means.means()  # {} when no step was taken
    """

    def __init__(self):
        self.steps: list[dict[str, Tensor]] = []

    def add(self, values: dict[str, Tensor]) -> None:
        self.steps.append({name: value.detach() for name, value in values.items()})

    def means(self) -> dict[str, float]:
        if not self.steps:
            return {}
        names = tuple(self.steps[0])
        read = torch.stack([step[name] for step in self.steps for name in names]).view(len(self.steps), -1)
        totals = dict.fromkeys(names, 0.0)
        for row in read.tolist():  # a plain running sum: Python's sum() of floats compensates from 3.12 on
            for name, value in zip(names, row):
                totals[name] += value
        return {name: total / len(self.steps) for name, total in totals.items()}


def never() -> bool:
    return False


class Interruptible:
    """``interrupted``: what an updater asks between the gradient steps of one update; True (a stop was
    asked, or the supervisor is gone) ends the update after the step it has taken, so a long update never
    holds a stop back for longer than one gradient step. The learner loop sets it; by itself it never says
    True."""

    interrupted: Callable[[], bool] = staticmethod(never)


class SavesParts:
    """``state_dict``/``load_state_dict`` over the networks and optimisers that ``parts()`` names and the
    numbers that ``counters`` names, so an updater's checkpoint is plain state dicts and numbers that load
    with weights_only=True."""

    counters: tuple[str, ...] = ()

    def state_dict(self) -> dict:
        return {**{name: part.state_dict() for name, part in self.parts().items()},
                **{name: getattr(self, name) for name in self.counters}}

    def load_state_dict(self, state: dict) -> None:
        for name, part in self.parts().items():
            part.load_state_dict(state[name])
        for name in self.counters:
            setattr(self, name, state[name])


def set_annealed_rates(optimizer: Adam, done: float, budget: float, *rates: float) -> None:
    """Each of ``optimizer``'s parameter groups, in order, at its rate of ``rates`` ``annealed`` over ``budget``."""
    if len(rates) != len(optimizer.param_groups):
        raise ValueError(f"{len(rates)} rates for {len(optimizer.param_groups)} parameter groups")
    for group, rate in zip(optimizer.param_groups, rates):
        group["lr"] = annealed(rate, done, budget)


def clip_and_step(optimizer: Adam, loss: Tensor, parameters, max_grad_norm: float) -> float | None:
    """Backward, clip the global gradient norm of ``parameters`` (a tensor or an iterable of them, of one
    dtype), step; returns the norm before clipping.

    A loss or gradient that is not finite skips the step and returns None: one bad sample (a chunk
    that got past validation, an overflow) must never reach the weights, which actors then refuse or
    act on with NaN probabilities. The caller counts the skip (``skipped_updates``)."""
    norms = clip_apart_and_step(optimizer, loss, [parameters], max_grad_norm)
    return None if norms is None else norms[0]


def clip_apart_and_step(optimizer: Adam, loss: Tensor, groups, max_grad_norm: float) -> list[float] | None:
    """``clip_and_step`` with each of ``groups`` (each a tensor or an iterable of them) clipped to
    ``max_grad_norm`` on its own: a policy's and a critic's gradients, whose norms differ by a hundred
    times early on, so that a clip of both together rescales the policy's step by the critic's error.
    Returns each group's norm before clipping, or None where the loss or any gradient is not finite."""
    optimizer.zero_grad()
    if not torch.isfinite(loss):
        return None
    loss.backward()
    clipped, norms = [], []
    for parameters in groups:
        params = [p for p in ([parameters] if isinstance(parameters, torch.Tensor) else parameters)
                  if p.grad is not None]
        if not params:  # the loss reaches none of them: nothing to clip
            norms.append(0.0)
            continue
        total = gradient_norm(params)
        norm = float(total)  # read out of torch once: the finiteness check and the returned norm
        if not math.isfinite(norm):
            optimizer.zero_grad()
            return None
        clipped.append((params, total))
        norms.append(norm)
    for params, total in clipped:
        scale_gradients(params, max_grad_norm, total)
    optimizer.step()
    return norms


# torch's per-tensor norms and in-place products, private to torch: looked up by these names at each clip
PRIVATE_NORMS, PRIVATE_PRODUCT = "_foreach_norm", "_foreach_mul_"


def gradient_norm(params: list[Tensor]) -> Tensor:
    """The global 2-norm of ``params``' gradients (of one dtype), as torch.nn.utils.get_total_norm computes
    it, bit for bit: the norm of ``torch._foreach_norm``'s norms, without get_total_norm's grouping of the
    tensors by device and dtype on every call (bench/torch_paths.py); get_total_norm itself where this
    torch lacks the private function or it refuses the call."""
    norms = getattr(torch, PRIVATE_NORMS, None)
    grads = [p.grad for p in params]
    if norms is not None:
        try:
            return torch.linalg.vector_norm(torch.stack(norms(grads)))
        except TypeError:  # another signature: the public function knows this torch's
            pass
    return torch.nn.utils.get_total_norm(grads, foreach=True)


def scale_gradients(params: list[Tensor], max_norm: float, total: Tensor) -> None:
    """``params``' gradients times min(1, max_norm / (total + 1e-6)), their global norm ``total`` then at
    most ``max_norm``: torch.nn.utils.clip_grads_with_norm_'s product, bit for bit, through
    ``torch._foreach_mul_``, or clip_grads_with_norm_ itself (as ``gradient_norm`` falls back)."""
    product = getattr(torch, PRIVATE_PRODUCT, None)
    if product is not None:
        try:
            product([p.grad for p in params], torch.clamp(max_norm / (total + 1e-6), max=1.0))
            return
        except TypeError:
            pass
    torch.nn.utils.clip_grads_with_norm_(params, max_norm, total, foreach=True)


def step_policy_and_critic(optimizer: Adam, loss: Tensor, policy, critic, max_grad_norm: float,
                           apart: bool) -> float | None:
    """One optimizer step on a loss of a policy and (optionally, ``critic`` None) its critic, clipped to
    ``max_grad_norm`` together (their global norm) or ``apart`` (each network's own). Returns the norm
    the policy's gradient was clipped against, so that the caller can count the steps where the clip
    scaled the policy's step; None where the step was skipped (``clip_and_step``)."""
    groups = [list(policy.parameters())] + ([list(critic.parameters())] if critic is not None else [])
    if apart:
        norms = clip_apart_and_step(optimizer, loss, groups, max_grad_norm)
        return None if norms is None else norms[0]
    return clip_and_step(optimizer, loss, [p for group in groups for p in group], max_grad_norm)
