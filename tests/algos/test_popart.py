"""PopArt critics (--value-norm popart): values in discounted return, targets learnt in standard deviations."""
from __future__ import annotations

import pytest
import torch

from tests.helpers import small_config
from zenrl.algos import get_algorithm
from zenrl.algos.networks import ObservationNormalizer, ValueNet


def critic(tmp_path, value_norm: str) -> ValueNet:
    torch.manual_seed(0)
    cfg = small_config(tmp_path, "ac", value_norm=value_norm)
    return ValueNet(cfg, 6, ObservationNormalizer(6))


def test_fitting_the_targets_moves_the_statistics_and_leaves_every_value_as_it_was(tmp_path):
    net = critic(tmp_path, "popart")
    obs = torch.randn(64, 6)
    before = net(obs)
    targets = torch.tensor([-10.0, -30.0, -50.0])
    net.fit_targets(targets)  # the first batch's statistics are taken whole
    assert net.target_mean.item() == pytest.approx(-30.0)
    assert net.target_std.item() == pytest.approx(targets.std(unbiased=False).item(), rel=1e-5)
    torch.testing.assert_close(net(obs), before, rtol=0, atol=1e-4)
    net.fit_targets(torch.full((8,), -60.0))  # later batches move them by POPART_RATE of the way
    assert net.target_mean.item() == pytest.approx(-30.0 + ValueNet.POPART_RATE * (-60.0 + 30.0))
    torch.testing.assert_close(net(obs), before, rtol=0, atol=1e-4)
    # the loss's error is in standard deviations of the targets
    error = net.scaled_error(torch.tensor([-20.0]), torch.tensor([-30.0]))
    assert error.item() == pytest.approx(10.0 / net.target_std.item())
    net.fit_targets(torch.tensor([float("nan"), float("inf")]))  # left out: nothing moves
    assert net.target_batches.item() == 2


def test_without_popart_the_critic_is_as_it_was_and_has_no_statistics(tmp_path):
    net = critic(tmp_path, "none")
    obs = torch.randn(16, 6)
    before = net(obs)
    net.fit_targets(torch.tensor([-10.0, -30.0]))
    torch.testing.assert_close(net(obs), before, rtol=0, atol=0)
    assert "target_mean" not in net.state_dict()
    assert net.scaled_error(torch.tensor([-20.0]), torch.tensor([-30.0])).item() == 10.0


def test_a_popart_critic_fits_returns_far_from_zero_in_fewer_steps(tmp_path):
    """Targets near -40 with a spread of 10, as Acrobot's discounted values are: 100 Adam steps at the
    actor-critic's critic rate leave the plain critic far off, the PopArt one close."""
    obs = torch.randn(64, 6, generator=torch.Generator().manual_seed(1))
    targets = -40.0 + 10.0 * torch.tanh(obs[:, 0])
    errors = {}
    for value_norm in ("none", "popart"):
        net = critic(tmp_path / value_norm, value_norm)
        optimizer = torch.optim.Adam(net.parameters(), lr=3e-3)
        for _ in range(100):
            net.fit_targets(targets)
            loss = 0.5 * net.scaled_error(net(obs), targets).pow(2).mean()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
        errors[value_norm] = (net(obs) - targets).abs().mean().item()
    assert errors["popart"] < 4.0 < errors["none"], errors


@pytest.mark.parametrize("algo, settings", [("ppo", {}), ("ac", {}), ("reinforce", {"baseline": "value"})])
def test_a_learner_with_popart_saves_and_restores_its_statistics(tmp_path, algo, settings):
    from tests.helpers import ACROBOT
    cfg = small_config(tmp_path, algo, value_norm="popart", **settings)
    learner = get_algorithm(algo).make_updater(cfg, ACROBOT)
    learner.critic.fit_targets(torch.tensor([-5.0, -25.0]))
    state = learner.state_dict()
    again = get_algorithm(algo).make_updater(cfg, ACROBOT)
    again.load_state_dict(state)
    assert again.critic.target_mean.item() == pytest.approx(-15.0)
