"""The actor-critic's adaptive entropy weight (--target-entropy), as discrete SAC adapts its temperature."""
from __future__ import annotations

import pytest
import torch

from tests.helpers import ACROBOT, small_config
from zenrl.algos import ConfigError, get_algorithm
from zenrl.algos.networks import EntropyCoefficient


@pytest.mark.parametrize("entropy, moves", [(0.05, "up"), (0.9, "down")])
def test_the_weight_rises_while_the_entropy_is_below_its_target_and_falls_above(entropy, moves):
    coef = EntropyCoefficient(0.01, target=0.3)
    optimizer = torch.optim.SGD(coef.parameters(), lr=0.1)
    for _ in range(10):
        optimizer.zero_grad()
        coef.loss(torch.tensor(entropy)).backward()
        optimizer.step()
    # d loss / d log(coef) = entropy - target: ten steps of 0.1 x 0.25 (up) or x 0.6 (down)
    expected = 0.01 * float(torch.exp(torch.tensor(10 * 0.1 * (0.3 - entropy))))
    assert coef().item() == pytest.approx(expected, rel=1e-5)
    assert (coef().item() > 0.01) == (moves == "up")


def test_an_actor_critic_with_a_target_logs_and_keeps_its_weight(tmp_path):
    cfg = small_config(tmp_path, "ac", target_entropy=0.3, ent_coef=0.02)
    learner = get_algorithm("ac").make_updater(cfg, ACROBOT)
    assert learner.metric_names[-1] == "ent_coef"
    learner.entropy_coef.log_coef.data.fill_(-2.0)
    again = get_algorithm("ac").make_updater(cfg, ACROBOT)
    again.load_state_dict(learner.state_dict())
    assert again.entropy_coef.log_coef.item() == -2.0
    plain = get_algorithm("ac").make_updater(small_config(tmp_path / "plain", "ac"), ACROBOT)
    assert plain.entropy_coef is None and "ent_coef" not in plain.metric_names
    assert "entropy_coef" not in plain.state_dict()
    with pytest.raises(ConfigError, match="--ent-coef"):
        small_config(tmp_path / "zero", "ac", target_entropy=0.3, ent_coef=0.0)
