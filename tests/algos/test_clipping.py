"""Gradient clipping of a policy and its critic: together (the global norm) or apart (each network's own).
``clip_and_step`` clips as torch's clip_grad_norm_ does, bit for bit, and skips a step whose loss or
gradient is not finite: counted, and never reaching the weights."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from tests.helpers import ACROBOT, make_chunk, small_config
from zenrl.algos import base, get_algorithm
from zenrl.algos.adam import Adam
from zenrl.algos.base import clip_and_step, clip_apart_and_step, step_policy_and_critic


def two_networks():
    """A "policy" whose loss gradient has norm 0.3 and a "critic" whose has norm 4.0."""
    policy, critic = torch.nn.Linear(1, 1, bias=False), torch.nn.Linear(1, 1, bias=False)
    for net in (policy, critic):
        torch.nn.init.zeros_(net.weight)
    loss = (0.3 * policy.weight).sum() + (4.0 * critic.weight).sum()
    return policy, critic, loss


def test_apart_each_network_is_clipped_to_the_limit_on_its_own():
    policy, critic, loss = two_networks()
    optimizer = torch.optim.SGD([*policy.parameters(), *critic.parameters()], lr=1.0)
    assert clip_apart_and_step(optimizer, loss, [policy.parameters(), critic.parameters()], 1.0) == \
        pytest.approx([0.3, 4.0])
    # the policy's gradient is under the limit and steps whole; the critic's is cut to norm 1
    assert policy.weight.item() == pytest.approx(-0.3) and critic.weight.item() == pytest.approx(-1.0, rel=1e-5)


@pytest.mark.parametrize("apart", [False, True])
def test_the_norm_returned_is_what_the_policys_step_was_clipped_against(apart):
    policy, critic, loss = two_networks()
    optimizer = torch.optim.SGD([*policy.parameters(), *critic.parameters()], lr=1.0)
    norm = step_policy_and_critic(optimizer, loss, policy, critic, 1.0, apart)
    together = float(np.hypot(0.3, 4.0))
    assert norm == pytest.approx(0.3 if apart else together)
    # together, the critic's error shrinks the policy's step 13-fold
    assert policy.weight.item() == pytest.approx(-0.3 if apart else -0.3 / together, rel=1e-5)
    nothing, _, _ = two_networks()
    assert step_policy_and_critic(optimizer, loss * float("nan"), nothing, None, 1.0, apart) is None


def clipped_steps(steps: int = 5) -> list[torch.Tensor]:
    """The weights of two 64-wide MLPs after ``steps`` Adam steps of a loss whose gradients are clipped to 0.5."""
    torch.manual_seed(0)
    nets = [torch.nn.Sequential(torch.nn.Linear(6, 64), torch.nn.Tanh(), torch.nn.Linear(64, 3)) for _ in range(2)]
    params = [p for net in nets for p in net.parameters()]
    optimizer = Adam(params)
    x = torch.randn(32, 6, generator=torch.Generator().manual_seed(1))
    for _ in range(steps):
        assert clip_and_step(optimizer, sum(net(x).pow(2).mean() for net in nets), params, 0.5) > 0.5  # it clips
    return [p.detach().clone() for p in params]


def test_without_the_private_functions_the_public_ones_clip_the_same(monkeypatch):
    private = clipped_steps()
    calls = []
    for public in ("get_total_norm", "clip_grads_with_norm_"):
        original = getattr(torch.nn.utils, public)
        monkeypatch.setattr(torch.nn.utils, public,
                            lambda *a, _name=public, _f=original, **k: calls.append(_name) or _f(*a, **k))
    monkeypatch.setattr(base, "PRIVATE_NORMS", "_no_such_norms_")  # torch's public functions keep their own
    monkeypatch.setattr(base, "PRIVATE_PRODUCT", "_no_such_product_")
    fallback = clipped_steps()
    assert calls == ["get_total_norm", "clip_grads_with_norm_"] * 5
    assert all(torch.equal(a, b) for a, b in zip(private, fallback))


def test_private_functions_of_another_signature_give_way_to_the_public_ones(monkeypatch):
    private = clipped_steps()

    def refuses(*args):
        raise TypeError("takes other arguments")

    for name in ("_refusing_norms_", "_refusing_product_"):
        monkeypatch.setattr(torch, name, refuses, raising=False)
    monkeypatch.setattr(base, "PRIVATE_NORMS", "_refusing_norms_")
    monkeypatch.setattr(base, "PRIVATE_PRODUCT", "_refusing_product_")
    assert all(torch.equal(a, b) for a, b in zip(private, clipped_steps()))


@pytest.mark.parametrize("algo, settings", [("ppo", {}), ("reinforce", {"baseline": "value"})])
def test_an_update_reports_how_often_the_clip_scaled_the_policys_step(tmp_path, algo, settings):
    for apart in (False, True):
        sizes = {"batch_steps": 32, "minibatch_size": 16} if algo == "ppo" else {"episodes_per_update": 3}
        cfg = small_config(tmp_path / str(apart), algo, clip_apart=apart, **sizes, **settings)
        learner = get_algorithm(algo).make_updater(cfg, ACROBOT)
        seq = 0
        while not learner.ready():
            terminated = np.zeros((cfg.chunk_steps, cfg.envs_per_actor), dtype=bool)
            terminated[-1] = True
            rewards = -np.ones(terminated.shape, dtype=np.float32)
            rewards[:, 0] = -3.0  # returns that differ, so that REINFORCE's batch is not silent
            learner.observe(make_chunk(steps=cfg.chunk_steps, envs=cfg.envs_per_actor, run_id=cfg.run_id,
                                       actor_id=0, seq=seq, policy_version=0, truncate_at=None, terminate_at=None,
                                       terminated=terminated, rewards=rewards,
                                       episode_steps=np.zeros(cfg.envs_per_actor, dtype=np.int64)), version=0)
            seq += 1
        metrics = learner.update()
        assert 0.0 <= metrics["clipped_steps"] <= 1.0 and "clipped_steps" in learner.metric_names


def test_a_non_finite_loss_skips_the_update_is_counted_and_never_reaches_the_weights():
    algorithm = get_algorithm("ppo")
    cfg = algorithm.config(envs_per_actor=4, chunk_steps=8, batch_steps=32, minibatch_size=16, epochs=2)
    learner = algorithm.make_updater(cfg, ACROBOT)
    before = {k: v.clone() for k, v in learner.policy.state_dict().items()}
    # Past the decoder (defence in depth): rewards near float32's limit sum to inf returns, and the loss NaN.
    chunk = make_chunk(steps=8, envs=4, policy_version=0, rewards=np.full((8, 4), 3e38, np.float32))
    learner.observe(chunk, version=0)
    assert learner.ready()
    learner.update()
    assert learner.skipped_updates == 4  # 2 epochs x 2 minibatches, every one skipped
    for name, value in learner.policy.state_dict().items():
        if not name.startswith("normalizer."):  # the statistics of the (valid) observations do move
            torch.testing.assert_close(value, before[name])


def test_clip_and_step_skips_a_non_finite_loss_and_a_non_finite_gradient():
    weight = torch.nn.Parameter(torch.ones(3))
    optimizer = torch.optim.SGD([weight], lr=0.1)
    assert clip_and_step(optimizer, (weight * float("nan")).sum(), [weight], 1.0) is None
    # A finite loss whose gradient is infinite: d sqrt(x) / dx at 0.
    assert clip_and_step(optimizer, torch.sqrt(weight - weight.detach()).sum(), [weight], 1.0) is None
    torch.testing.assert_close(weight.detach(), torch.ones(3))
    assert clip_and_step(optimizer, weight.sum(), [weight], 1.0) is not None
    assert (weight.detach() < 1).all()


@pytest.mark.parametrize("max_norm", [0.05, 100.0])  # clipping, and a norm under the limit
def test_clip_and_step_clips_as_torch_clip_grad_norm_does_bit_for_bit(max_norm):
    nets = []
    for _ in range(2):
        torch.manual_seed(0)
        nets.append(torch.nn.Sequential(torch.nn.Linear(6, 64), torch.nn.Tanh(), torch.nn.Linear(64, 3)))
    x = torch.randn(256, 6, generator=torch.Generator().manual_seed(1))
    ours, theirs = nets
    norm = clip_and_step(torch.optim.SGD(ours.parameters(), lr=0.1), ours(x).pow(2).mean(), ours.parameters(), max_norm)
    theirs(x).pow(2).mean().backward()
    expected = torch.nn.utils.clip_grad_norm_(theirs.parameters(), max_norm)
    torch.optim.SGD(theirs.parameters(), lr=0.1).step()
    assert norm == float(expected)
    assert all(torch.equal(a, b) for a, b in zip(ours.parameters(), theirs.parameters()))


def test_clip_and_step_takes_a_single_tensor_and_a_loss_that_reaches_none_of_its_parameters():
    weight = torch.nn.Parameter(torch.ones(3))
    assert clip_and_step(torch.optim.SGD([weight], lr=0.1), (3 * weight).sum(), weight, 1.0) == pytest.approx(3 ** 1.5)
    assert (weight.detach() < 1).all()
    # As clip_grad_norm_: a norm of 0, nothing clipped, and the optimizer still steps what it holds
    clipped, other = torch.nn.Parameter(torch.ones(3)), torch.nn.Parameter(torch.ones(3))
    assert clip_and_step(torch.optim.SGD([clipped, other], lr=0.1), other.sum(), [clipped], 1.0) == 0.0
    assert torch.equal(clipped.detach(), torch.ones(3)) and torch.equal(other.detach(), torch.full((3,), 0.9))
