"""The observation normalizer: its statistics, that they travel with the weights, when they move, and the
rows it leaves out (not finite, or a batch that would overflow it)."""
from __future__ import annotations

import numpy as np
import torch

from tests.helpers import ACROBOT, make_chunk
from zenrl.algos import get_algorithm
from zenrl.algos.networks import CategoricalPolicy, ObservationNormalizer


def test_statistics_over_several_batches_equal_those_of_all_observations_at_once():
    rng = np.random.default_rng(0)
    batches = [rng.normal(loc=[0, 3, -2], scale=[1, 5, 0.1], size=(n, 3)) for n in (1, 7, 250)]
    normalizer = ObservationNormalizer(3)
    for batch in batches:
        normalizer.update(torch.as_tensor(batch, dtype=torch.float32))
    everything = np.concatenate(batches)
    np.testing.assert_allclose(normalizer.mean.numpy(), everything.mean(0), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(normalizer.var.numpy(), everything.var(0), rtol=1e-4)
    assert normalizer.count.item() == len(everything)


def test_observations_are_standardised_and_clipped():
    normalizer = ObservationNormalizer(2)
    normalizer.update(torch.tensor([[0.0, 10.0], [2.0, 30.0]]))  # mean (1, 20), std (1, 10)
    out = normalizer(torch.tensor([[1.0, 40.0], [3.0, 2000.0]]))
    torch.testing.assert_close(out, torch.tensor([[0.0, 2.0], [2.0, ObservationNormalizer.CLIP]]))


def test_a_disabled_normalizer_passes_observations_through_and_learns_nothing():
    normalizer = ObservationNormalizer(2, enabled=False)
    normalizer.update(torch.tensor([[5.0, 7.0], [9.0, 1.0]]))
    obs = torch.tensor([[5.0, 70.0]])
    torch.testing.assert_close(normalizer(obs), obs)
    assert normalizer.count.item() == 0


def test_statistics_travel_with_the_weights_so_an_actor_acts_as_the_learner_does():
    cfg = get_algorithm("ppo").config()
    learner_side, actor_side = CategoricalPolicy(cfg, 6, 3), CategoricalPolicy(cfg, 6, 3)
    learner_side.normalizer.update(torch.randn(100, 6) * 4 + 2)
    state = learner_side.state_dict()
    assert {"normalizer.mean", "normalizer.var", "normalizer.count"} <= set(state)
    actor_side.load_state_dict(state)
    obs = torch.randn(20, 6) * 4
    torch.testing.assert_close(actor_side.describe(obs)["probs"], learner_side.describe(obs)["probs"])


def _on_policy_chunk(policy: CategoricalPolicy, steps: int, envs: int, seed: int):
    """A chunk whose behaviour log-probs are the policy's own: data acted with zero lag."""
    chunk = make_chunk(steps=steps, envs=envs, seed=seed, policy_version=0, truncate_at=None, terminate_at=None,
                       final_observations=np.zeros((0, 6), np.float32))
    chunk = chunk._replace(observations=chunk.observations * 5)  # far from the statistics the policy starts with
    obs = torch.as_tensor(chunk.observations[:-1])
    logp = policy.distribution(obs).log_prob(torch.as_tensor(chunk.actions)).detach().numpy()
    return chunk._replace(behaviour_logp=logp.astype(np.float32))


def test_the_statistics_move_after_the_update_so_on_policy_importance_weights_are_exactly_one():
    algorithm = get_algorithm("ac")
    cfg = algorithm.config(envs_per_actor=4, chunk_steps=8, batch_steps=64)
    learner = algorithm.make_updater(cfg, ACROBOT)
    assert learner.critic.normalizer is learner.policy.normalizer  # one set of statistics
    for update in range(3):
        for i in range(2):
            learner.observe(_on_policy_chunk(learner.policy, 8, 4, seed=10 * update + i), version=update)
        assert learner.ready()
        metrics = learner.update()
        assert metrics["importance_weight"] == 1.0
    assert learner.policy.normalizer.count.item() == 3 * 64


def test_the_normalizer_ignores_non_finite_rows_and_batches_that_would_overflow_it():
    rng = np.random.default_rng(0)
    clean = torch.as_tensor(rng.normal(size=(50, 3)), dtype=torch.float32)
    reference, normalizer = ObservationNormalizer(3), ObservationNormalizer(3)
    reference.update(clean)
    dirty = torch.cat([clean[:20], torch.tensor([[float("nan"), 0, 0], [0, float("inf"), 0]]), clean[20:]])
    normalizer.update(dirty)
    torch.testing.assert_close(normalizer.mean, reference.mean)
    torch.testing.assert_close(normalizer.var, reference.var)
    assert normalizer.count.item() == 50
    normalizer.update(torch.tensor([[1e30, 0.0, 0.0], [0.0, 1.0, 2.0]]))  # variance ~1e60: inf in float32
    torch.testing.assert_close(normalizer.var, reference.var)
    assert torch.isfinite(normalizer(torch.zeros(1, 3))).all()
