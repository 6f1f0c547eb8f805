"""Critics at the returns' scale (--value-norm): values shown in discounted return, learnt in standard
deviations of the targets (popart), in units of 1 / (1 - gamma) (scale) or from rewards in units of the
discounted return's running spread (returns, SB3's VecNormalize(norm_reward=True))."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from tests.helpers import ACROBOT, make_chunk, small_config
from zenrl.algos import ConfigError, get_algorithm
from zenrl.algos.networks import ObservationNormalizer, ValueNet
from zenrl.algos.running_stats import ReturnScale


def critic(tmp_path, value_norm: str) -> ValueNet:
    torch.manual_seed(0)
    cfg = small_config(tmp_path, "ac", value_norm=value_norm)
    return ValueNet(cfg, 6, ObservationNormalizer(6), cfg.value_norm)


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


def test_a_fixed_scale_critic_shows_values_in_discounted_return_and_has_nothing_to_fit(tmp_path):
    net = critic(tmp_path, "scale")  # gamma 0.99: S = 1 / (1 - 0.99) = 100
    obs = torch.randn(16, 6)
    assert net.unit() == pytest.approx(100.0)
    torch.testing.assert_close(net(obs), 100.0 * net.net(obs).squeeze(-1))  # a fresh normalizer passes obs as they are
    assert net.scaled_error(torch.tensor([-20.0]), torch.tensor([-30.0])).item() == pytest.approx(0.1)
    before = net(obs)
    net.fit_targets(torch.tensor([-10.0, -30.0]))
    torch.testing.assert_close(net(obs), before, rtol=0, atol=0)
    assert set(net.state_dict()) == set(critic(tmp_path / "none", "none").state_dict())


@pytest.mark.parametrize("value_norm, unit", [("none", 1.0), ("scale", 100.0),
                                              ("returns", (24.0 + ReturnScale.EPSILON) ** 0.5)])
def test_the_critics_gradient_is_its_error_in_the_units_of_its_output(tmp_path, value_norm, unit):
    """The loss 0.5 x scaled_error^2 of V = unit x net(s): its gradient on the output layer's bias is the
    mean error over the unit, so that a critic near 0 whose targets are -50 takes a step toward them of
    about 0.5 with scale (S = 100), not 50 as without."""
    net = critic(tmp_path, value_norm)
    if value_norm == "returns":
        net.return_scale.var.fill_(24.0)  # as if the discounted returns seen had a variance of 24
    obs = torch.randn(32, 6)
    targets = torch.full((32,), -50.0)
    values = net(obs)
    (0.5 * net.scaled_error(values, targets).pow(2).mean()).backward()
    torch.testing.assert_close(net(obs), unit * net.net(obs).squeeze(-1))
    assert net.net[-1].bias.grad.item() == pytest.approx(((values - targets) / unit).mean().item(), rel=1e-5)


def sb3_reward_normalization(rewards: np.ndarray, dones: np.ndarray, gamma: float):
    """SB3's VecNormalize(norm_reward=True) step by step (step_wait, _update_reward, RunningMeanStd with
    epsilon 1e-4): every step's running returns, the running returns at the end, and (mean, var, count)."""
    returns = np.zeros(rewards.shape[1])
    mean, var, count = 0.0, 1.0, 1e-4
    seen = []
    for reward, done in zip(rewards, dones):
        returns = returns * gamma + reward
        seen.append(returns.copy())
        batch_mean, batch_var, batch_count = np.mean(returns), np.var(returns), returns.shape[0]
        delta = batch_mean - mean
        tot_count = count + batch_count
        new_mean = mean + delta * batch_count / tot_count
        m_2 = var * count + batch_var * batch_count + np.square(delta) * count * batch_count / tot_count
        mean, var, count = new_mean, m_2 / tot_count, tot_count
        returns[done] = 0
    return np.array(seen), returns, (mean, var, count)


def stream_chunks(actor_id: int = 0):
    """Two chunks of one actor's two envs, three steps each: env 0's episode terminates at its second
    step, env 1's is cut by the time limit at the fourth."""
    first = make_chunk(steps=3, envs=2, actor_id=actor_id, seq=0, terminate_at=(1, 0), truncate_at=None,
                       rewards=np.array([[-1, -2], [-1, 0], [-1, 1]], dtype=np.float32), episode_steps=np.array([0, 0]))
    second = make_chunk(steps=3, envs=2, actor_id=actor_id, seq=1, terminate_at=None, truncate_at=(0, 1),
                        rewards=-np.ones((3, 2), dtype=np.float32), episode_steps=np.array([1, 3]))
    return first, second


def test_the_return_scale_keeps_each_streams_running_return_and_their_variance_as_sb3(tmp_path):
    scale = ReturnScale(gamma=0.9)
    first, second = stream_chunks()
    for chunk in (first, second):
        scale.observe(chunk)
    # env 0: -1, -1.9 (terminal: back to 0), -1 | -1.9, -2.71, -3.439; env 1: -2, -1.8, -0.62 | -1.558 (cut), -1, -1.9
    by_hand = np.array([[-1, -2], [-1.9, -1.8], [-1, -0.62], [-1.9, -1.558], [-2.71, -1], [-3.439, -1.9]])
    rewards = np.concatenate([first.rewards, second.rewards])
    dones = np.concatenate([first.terminated | first.truncated, second.terminated | second.truncated])
    seen, sb3_returns, (mean, var, count) = sb3_reward_normalization(rewards, dones, 0.9)
    np.testing.assert_allclose(seen, by_hand, rtol=1e-6)
    np.testing.assert_allclose(scale.running[0], sb3_returns, rtol=1e-6)
    np.testing.assert_allclose(scale.running[0], [-3.439, -1.9], rtol=1e-6)
    assert scale.count.item() == pytest.approx(count, rel=1e-12) and count == pytest.approx(12.0001)
    assert scale.mean.item() == pytest.approx(mean, rel=1e-6)
    assert scale.var.item() == pytest.approx(var, rel=1e-6)
    assert scale.scale().item() == pytest.approx(np.sqrt(var + 1e-8), rel=1e-6)
    # every reward the update learns is r / scale clipped to +-10: in discounted return, clipped to +-10 scales
    bound = 10 * scale.scale().item()
    np.testing.assert_allclose(scale.clip(torch.tensor([1e6, -1.0, -1e6])).numpy(), [bound, -1.0, -bound], rtol=1e-6)


def test_a_stream_whose_chunks_do_not_follow_on_starts_its_running_return_again():
    scale = ReturnScale(gamma=0.9)
    first, second = stream_chunks()
    scale.observe(first)
    scale.observe(second._replace(seq=5))  # chunks 1 to 4 lost: what came before is not this episode's
    np.testing.assert_allclose(scale.running[0], [-2.71, -1.9], rtol=1e-6)
    again = ReturnScale(gamma=0.9)
    again.observe(first)
    again.observe(second._replace(episode_steps=np.array([0, 3])))  # env 0's episode starts with the chunk
    np.testing.assert_allclose(again.running[0], [-2.71, -1.9], rtol=1e-6)


@pytest.mark.parametrize("algo, settings", [("ppo", {"batch_steps": 128, "minibatch_size": 32}),
                                            ("ac", {"batch_steps": 128})])
def test_with_the_return_scale_a_learners_update_does_not_depend_on_the_rewards_scale(tmp_path, algo, settings):
    """Rewards ten times larger: the losses of one update are the same (the policy's advantages and the
    critic's targets are learnt in units of the return scale), and the values shown are ten times larger."""
    metrics = {}
    for factor in (1.0, 10.0):
        cfg = small_config(tmp_path / str(factor), algo, value_norm="returns", **settings)
        torch.manual_seed(0)
        learner = get_algorithm(algo).make_updater(cfg, ACROBOT)
        for seq in range(4):  # 4 chunks of 8 steps of 4 envs: one batch
            chunk = make_chunk(steps=8, envs=4, seed=seq, actor_id=0, seq=seq, truncate_at=None, terminate_at=(3, 1))
            learner.observe(chunk._replace(rewards=chunk.rewards * np.float32(factor)), version=3)
        assert learner.ready() and learner.critic.return_scale.count.item() == pytest.approx(128.0001)
        metrics[factor] = learner.update()
    small, large = metrics[1.0], metrics[10.0]
    for name in ("loss_policy", "loss_value", "entropy"):
        assert large[name] == pytest.approx(small[name], rel=1e-3, abs=1e-6), name
    assert large["value_mean"] == pytest.approx(10 * small["value_mean"], rel=1e-3)


@pytest.mark.parametrize("algo", ["ppo", "ac"])
def test_a_checkpoint_of_a_learner_with_the_return_scale_keeps_its_statistics(tmp_path, algo):
    """Through what a resume and zenrl.load read: the checkpoint's state, checked, then loaded."""
    from zenrl.learner.checkpoints import checkpoint_state, load_updater
    from zenrl.learner.run_files import RunFileError
    from zenrl.learner.stats import RunStats

    cfg = small_config(tmp_path, algo, value_norm="returns")
    learner = get_algorithm(algo).make_updater(cfg, ACROBOT)
    for chunk in stream_chunks():
        learner.observe(chunk, version=0)
    checkpoint = checkpoint_state(cfg, learner, RunStats(-100.0))
    again = load_updater(cfg, checkpoint)
    for name in ("mean", "var", "count"):
        assert getattr(again.critic.return_scale, name).item() == getattr(learner.critic.return_scale, name).item()
    obs = torch.randn(8, 6)
    torch.testing.assert_close(again.critic(obs), learner.critic(obs), rtol=0, atol=0)
    checkpoint["learner"]["critic"]["return_scale.var"] = torch.tensor(-1.0, dtype=torch.float64)
    with pytest.raises(RunFileError, match=r"learner.critic.return_scale.var holds values outside \[0, inf\]"):
        load_updater(cfg, checkpoint)


def test_the_settings_a_value_scale_cannot_take_are_refused(tmp_path):
    with pytest.raises(ConfigError, match="--gamma below 1"):
        get_algorithm("ppo").config(value_norm="scale", gamma=1.0).validate()
    with pytest.raises(ConfigError, match="--value-norm must be one of"):
        get_algorithm("reinforce").config(baseline="value", value_norm="returns").validate()
    get_algorithm("ac").config(value_norm="returns", gamma=1.0).validate()


@pytest.mark.parametrize("algo", ["ppo", "ac", "reinforce"])
def test_every_config_with_a_critic_refuses_a_fixed_scale_without_discount(algo):
    """--value-norm scale's unit, 1 / (1 - gamma), has no value at gamma 1: each of the three configs that take
    --value-norm refuses it there, and takes it below."""
    with pytest.raises(ConfigError, match=r"^--value-norm scale learns values in units of 1 / \(1 - gamma\): it "
                                          r"needs --gamma below 1, got 1.0$"):
        get_algorithm(algo).config(value_norm="scale", gamma=1.0).validate()
    get_algorithm(algo).config(value_norm="scale", gamma=0.99).validate()
