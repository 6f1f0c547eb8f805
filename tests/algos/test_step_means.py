"""An update's metrics read out of torch in one call (``as_floats``, ``StepMeans``) are the numbers that an
``.item()`` per value and step gave, bit for bit."""
from __future__ import annotations

import torch

from zenrl.algos.base import StepMeans, as_floats


def losses_of_steps(steps: int) -> list[dict[str, torch.Tensor]]:
    """Made-up losses of ``steps`` gradient steps: one with a graph, one without, float32 as the updaters'."""
    generator = torch.Generator().manual_seed(0)
    weight = torch.ones((), requires_grad=True)
    return [{"loss_policy": weight * torch.rand((), generator=generator) * 3.7,
             "clip_fraction": (torch.rand(64, generator=generator) > 0.8).float().mean()} for _ in range(steps)]


def test_as_floats_reads_each_value_as_item_does():
    [losses] = losses_of_steps(1)
    assert as_floats(losses) == {name: value.item() for name, value in losses.items()}


def test_step_means_are_the_running_sums_of_item_over_the_steps():
    steps = losses_of_steps(16)
    means = StepMeans()
    totals: dict[str, float] = {}
    for losses in steps:
        means.add(losses)
        for name, value in losses.items():
            totals[name] = totals.get(name, 0.0) + value.item()
    assert means.means() == {name: total / len(steps) for name, total in totals.items()}
    assert StepMeans().means() == {}  # no step taken: no means
