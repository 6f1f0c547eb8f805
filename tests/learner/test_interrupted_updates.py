"""An update of many gradient steps asks its learner's ``interrupted`` between them and ends early when
it says True, keeping what it did: PPO after the minibatch in progress, DQN after the step in progress,
with the steps it did not take still owed. The learner loop starts no other update once a stop is asked."""
from __future__ import annotations

import time

import numpy as np

from tests.helpers import ACROBOT, RUN, make_chunk
from zenrl.algos import dqn, get_algorithm, ppo


def counted_steps(monkeypatch, module, name: str = "clip_and_step") -> list[int]:
    """Counts the calls of ``module``'s gradient step ``name``."""
    steps = [0]
    real = getattr(module, name)

    def step(*args, **kwargs):
        steps[0] += 1
        return real(*args, **kwargs)
    monkeypatch.setattr(module, name, step)
    return steps


def says_true_from(call: int):
    calls = [0]

    def interrupted() -> bool:
        calls[0] += 1
        return calls[0] >= call
    return interrupted


def test_a_ppo_update_ends_at_the_next_minibatch_once_interrupted(monkeypatch):
    cfg = get_algorithm("ppo").config(run_id=RUN, chunk_steps=2, envs_per_actor=2, batch_steps=4, minibatch_size=1,
                                      epochs=5).validate()
    steps = counted_steps(monkeypatch, ppo, "step_policy_and_critic")
    learner = get_algorithm("ppo").make_updater(cfg, ACROBOT)
    learner.observe(make_chunk(steps=2, envs=2, seq=0, policy_version=0, truncate_at=None, terminate_at=None), 0)
    assert learner.ready()
    metrics = learner.update()  # by itself: never interrupted, every minibatch of every epoch
    assert steps[0] == 5 * 4 and np.isfinite(metrics["loss_policy"])
    steps[0] = 0
    learner.observe(make_chunk(steps=2, envs=2, seq=1, policy_version=1, truncate_at=None, terminate_at=None), 1)
    learner.interrupted = says_true_from(4)  # asked before the epoch, then before each minibatch
    before = [p.detach().clone() for p in learner.policy.parameters()]
    metrics = learner.update()
    assert steps[0] == 2 and learner.weights_due and np.isfinite(metrics["loss_policy"])
    assert any((a != b).any() for a, b in zip(before, learner.policy.parameters()))  # the steps taken count


def test_a_dqn_update_ends_after_its_step_once_interrupted_and_the_rest_stay_owed(monkeypatch):
    cfg = get_algorithm("dqn").config(run_id=RUN, chunk_steps=4, envs_per_actor=4, learning_starts=8, batch_size=4,
                                      broadcast_every=16, steps=100_000).validate()
    steps = counted_steps(monkeypatch, dqn)
    learner = get_algorithm("dqn").make_updater(cfg, ACROBOT)
    for seq in range(3):
        learner.observe(make_chunk(steps=4, envs=4, seq=seq, truncate_at=None, terminate_at=None), 0)
    owed = learner.owed_updates
    assert owed >= 3 and learner.ready()
    learner.interrupted = says_true_from(1)
    learner.update()
    assert steps[0] == 1 and learner.gradient_steps == 1 and learner.owed_updates == owed - 1


def test_the_learner_loop_starts_no_update_once_a_stop_is_asked(tmp_path, session):
    """Not on a chunk that completes a batch, nor on a partial one with every actor at its window."""
    from zenrl.actors.actor import Actor
    from zenrl.launch.rundir import prepare
    from zenrl.learner.learner import LearnerLoop
    cfg = prepare(get_algorithm("ppo").config(mode="inprocess", run_dir=str(tmp_path), run_id="stop-test",
                                              progress_every=0, envs_per_actor=4, chunk_steps=8, batch_steps=64,
                                              minibatch_size=32))
    asked = [False]
    learner = LearnerLoop(cfg, get_algorithm("ppo"), session, tmp_path, interrupted=lambda: asked[0])
    actor = Actor(cfg, get_algorithm("ppo"), session, 0, 1)

    def step():
        if actor.has_credit():
            actor.run_chunk()
        learner.poll(max_wait_s=0.01)
        actor.poll_learner()

    deadline = time.monotonic() + 60
    while learner.updates < 1:
        assert time.monotonic() < deadline, "no first update within 60 s"
        step()
    asked[0], updates = True, learner.updates
    while not learner.updater.ready() and learner.updates == updates:
        assert time.monotonic() < deadline, "no second batch within 60 s"
        step()
    for _ in range(50):
        step()
    assert learner.updates == updates and learner.updater.ready()
