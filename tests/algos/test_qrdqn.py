"""QR-DQN: the quantile Huber loss, its n-step targets from the target network, one update, its maps,
and a seeded run that learns."""
from __future__ import annotations

import numpy as np
import pytest
import torch

import zenrl
from tests.helpers import ACROBOT, RUN, make_chunk
from zenrl.algos import ConfigError, get_algorithm, memory
from zenrl.algos.qrdqn import quantile_fractions, quantile_huber_loss, quantile_targets
from zenrl.algos.replay import ReplayBuffer, Transitions
from zenrl.api import Agent

QRDQN = get_algorithm("qrdqn")


def learner_of(**settings):
    cfg = QRDQN.config(run_id=RUN, **settings).validate()
    return QRDQN.make_updater(cfg, ACROBOT)


def test_the_quantile_fractions_are_the_midpoints_of_n_equal_slices():
    torch.testing.assert_close(quantile_fractions(4), torch.tensor([0.125, 0.375, 0.625, 0.875]))


def test_the_quantile_huber_loss_against_a_hand_computed_answer():
    """N = 2 quantiles (tau 0.25, 0.75) against 3 targets, two samples; u = target - quantile, each
    term |tau - 1{u < 0}| x Huber(u) (0.5 u^2 within 1, |u| - 0.5 beyond), a mean over the targets,
    summed over the quantiles.

    Sample 0, quantiles (0, 1), targets (0.5, 3, 1). Quantile 0 lies below all three (weight 0.25):
    0.25 x (0.125 + 2.5 + 0.5) / 3. Quantile 1: u = -0.5 (weight 0.25), 2 (0.75), 0 (no loss):
    (0.03125 + 1.125) / 3. Summed: 0.6458333.
    Sample 1, quantiles (2, 2), targets (2, 1, 4): u = 0, -1, 2. Quantile 0: (0.75 x 0.5 + 0.25 x 1.5)
    / 3 = 0.25; quantile 1: (0.25 x 0.5 + 0.75 x 1.5) / 3 = 0.4166667. Summed: 0.6666667.
    The batch's mean: 0.65625."""
    quantiles = torch.tensor([[0.0, 1.0], [2.0, 2.0]], requires_grad=True)
    targets = torch.tensor([[0.5, 3.0, 1.0], [2.0, 1.0, 4.0]])
    loss = quantile_huber_loss(quantiles, targets)
    assert loss.item() == pytest.approx(0.65625)
    loss.backward()
    # d/d quantile_i = -(1 / (2 samples x 3 targets)) x the sum over j of weight x Huber'(u), Huber'(u) = u
    # within 1, sign(u) beyond: sample 0, 0.125 + 0.25 + 0.25 and -0.125 + 0.75 + 0; sample 1, -0.75 + 0.25
    # and -0.25 + 0.75
    torch.testing.assert_close(quantiles.grad, torch.tensor([[-5 / 48, -5 / 48], [1 / 12, -1 / 12]]))


def test_minimising_the_loss_puts_each_quantile_at_its_fraction_of_the_targets():
    """Regressed on samples of a uniform distribution on [0, 100] (wide against kappa = 1), quantile i
    settles near 100 * tau_i."""
    samples = torch.rand(1, 4000, generator=torch.Generator().manual_seed(0)) * 100
    quantiles = torch.full((1, 4), 50.0, requires_grad=True)
    optimizer = torch.optim.Adam([quantiles], lr=1.0)
    for _ in range(600):
        optimizer.zero_grad()
        quantile_huber_loss(quantiles, samples).backward()
        optimizer.step()
    np.testing.assert_allclose(quantiles.detach()[0].numpy(), [12.5, 37.5, 62.5, 87.5], atol=2.5)


def constant_quantiles(network, per_action: list[list[float]]) -> None:
    """Make ``network`` return the same quantiles for every observation: per action, its N quantiles."""
    last = network.q_net[-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.copy_(torch.tensor(per_action).flatten())


@pytest.mark.parametrize("double_dqn, bootstrap", [(True, (-4.0, 0.0)), (False, (10.0, 20.0))])
def test_targets_are_n_step_returns_plus_the_target_networks_quantiles(double_dqn, bootstrap):
    """One chunk of 4 steps of 3 envs, gamma 0.5, 3-step targets, 2 quantiles. The target network's
    quantiles: (1, 3), (10, 20), (-4, 0), means 2, 15, -2; the online network's means: 0, 0, 5. Double
    DQN bootstraps from action 2's quantiles (the online network's best), plain QR-DQN from action 1's.

    env 0 terminates at step 2, rewards 1, 2, 4: no bootstrap, 1 + 1 + 1 = 3, 2 + 2 = 4, 4.
    env 1, no end, rewards 1: steps 0 and 1 take 1.75 + 0.125 * the quantiles; steps 2, 3 wait.
    env 2 truncates at step 1, rewards 3: 4.5 + 0.25 * and 3 + 0.5 * the quantiles, bootstrapped from
    the final observation as any other step."""
    rewards = np.array([[1, 1, 3], [2, 1, 3], [4, 1, 3], [8, 1, 3]], dtype=np.float32)
    chunk = make_chunk(steps=4, envs=3, truncate_at=(1, 2), terminate_at=(2, 0), rewards=rewards)
    learner = learner_of(gamma=0.5, n_step=3, n_quantiles=2, double_dqn=double_dqn, learning_starts=10_000)
    constant_quantiles(learner.target, [[1, 3], [10, 20], [-4, 0]])
    constant_quantiles(learner.policy, [[0, 0], [0, 0], [5, 5]])
    learner.observe(chunk, 3)
    replay = learner.replay
    batch = Transitions(*(torch.as_tensor(getattr(replay, name)[:replay.size]) for name in ReplayBuffer.FIELDS))
    with torch.no_grad():
        got = quantile_targets(learner.policy, learner.target, batch, learner.cfg).numpy()
    z = np.array(bootstrap)
    expected = [[3, 3], [4, 4], [4, 4], 1.75 + 0.125 * z, 1.75 + 0.125 * z, 4.5 + 0.25 * z, 3 + 0.5 * z]
    np.testing.assert_allclose(sorted(map(tuple, got)), sorted(map(tuple, np.array(expected, np.float32))),
                               rtol=1e-6)


def test_one_update_steps_the_online_network_and_copies_it_to_the_target_on_schedule():
    learner = learner_of(batch_size=8, learning_starts=0, broadcast_every=4, target_update_every=3, n_quantiles=5)
    before = {k: v.clone() for k, v in learner.policy.state_dict().items()}
    learner.observe(make_chunk(steps=8, envs=4, truncate_at=None, terminate_at=None), 0)
    assert learner.ready()
    metrics = learner.update()
    assert set(metrics) == set(learner.metric_names) and all(np.isfinite(list(metrics.values())))
    assert metrics["gradient_steps"] == 4 and learner.weights_due and learner.skipped_updates == 0
    assert metrics["return_std"] > 0  # five quantiles, spread by their initial weights
    after = learner.policy.state_dict()
    assert not torch.equal(before["q_net.4.weight"], after["q_net.4.weight"])
    target = learner.target.state_dict()
    # copied after the 3rd gradient step: neither the initial weights nor the 4th step's
    assert not torch.equal(target["q_net.4.weight"], before["q_net.4.weight"])
    assert not torch.equal(target["q_net.4.weight"], after["q_net.4.weight"])


def test_the_maps_show_q_as_the_quantiles_mean_and_the_greedy_actions_spread():
    learner = learner_of(n_quantiles=7)
    agent = Agent(learner.cfg, learner.policy, None, env_steps=0)
    maps = zenrl.plots.angle_maps(agent, v1=1.0, v2=-2.0, resolution=11)
    t1, t2 = maps["theta1"][3, 8], maps["theta2"][3, 8]
    obs = torch.tensor([[np.cos(t1), np.sin(t1), np.cos(t2), np.sin(t2), 1.0, -2.0]], dtype=torch.float32)
    with torch.no_grad():
        quantiles = learner.policy.quantiles(obs)[0].numpy()  # (3, 7)
    q = quantiles.mean(axis=1)
    np.testing.assert_allclose(maps["q"][3, 8], q, rtol=1e-5, atol=1e-6)
    assert maps["greedy"][3, 8] == q.argmax() and maps["value"][3, 8] == pytest.approx(q.max(), abs=1e-6)
    assert maps["return_std"][3, 8] == pytest.approx(quantiles[q.argmax()].std(), rel=1e-4)
    fig = zenrl.plots.maps(agent, resolution=11)
    drawn = [ax for ax in fig.axes if ax.images]
    assert len(drawn) == 9 and not [ax for ax in fig.axes if not ax.axison]
    spread = [ax for ax in drawn if ax.get_title() == "std of the greedy action's return"]
    assert len(spread) == 1
    np.testing.assert_allclose(np.asarray(spread[0].images[0].get_array()),
                               zenrl.plots.angle_maps(agent, resolution=11)["return_std"].T, rtol=1e-6)


def test_its_settings_are_its_own_and_the_quantile_head_counts_in_memory(monkeypatch):
    """The loss's N x N differences per sampled transition grow with the square of --n-quantiles: a
    setting that fits an actor's bound (1,000) but not this machine is refused, naming both flags."""
    assert QRDQN.config().n_quantiles == 25
    with pytest.raises(TypeError):
        get_algorithm("dqn").config(n_quantiles=25)
    with pytest.raises(ConfigError, match="--n-quantiles must be > 0"):
        QRDQN.config(n_quantiles=0).validate()
    monkeypatch.setattr(memory, "machine_memory", lambda: 8 << 30)
    QRDQN.config().validate().check_memory(ACROBOT)
    cfg = QRDQN.config(n_quantiles=1000, batch_size=1024).validate()
    with pytest.raises(ConfigError, match=r"^--n-quantiles 1000 with --batch-size 1024 would take 22\.9 GiB"):
        cfg.check_memory(ACROBOT)
