"""An env's record is all zenrl reads of it: a toy env of two joint angles, with a record registered
here (its own observation layout, action names, velocity bounds and frame drawing), trains and gets
its maps, its pair plot of visited states and its animation with no edit to zenrl."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from PIL import Image

import zenrl
from zenrl.actors.env_record import Drawing, EnvRecord, JointAngles
from zenrl.actors.envs import RECORDS, register_env_record

TOY_ID = "zenrl-test/TwoJoints-v0"


SPEED = 2.0  # the toy's largest |dtheta1|, |dtheta2|


def wrapped(angle):
    return (angle + np.pi) % (2 * np.pi) - np.pi


class TwoJoints(gym.Env):
    """Two joints: the first pushed left or right, the second swinging against it. Its observation is
    theta1 / pi, theta2 / pi, dtheta1 / SPEED, dtheta2 / SPEED, unlike Acrobot's cos and sin."""

    observation_space = spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32)
    action_space = spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.state = self.np_random.uniform(-0.5, 0.5, size=4)
        return self.observation(), {}

    def step(self, action):
        theta1, theta2, v1, _ = self.state
        v1 = float(np.clip(v1 + (0.3 if action else -0.3), -SPEED, SPEED))
        v2 = -0.5 * v1
        self.state = np.array([wrapped(theta1 + 0.2 * v1), wrapped(theta2 + 0.2 * v2), v1, v2])
        terminated = abs(self.state[0]) > 2.5
        return self.observation(), 0.0 if terminated else -1.0, bool(terminated), False, {}

    def observation(self):
        return toy_observations(self.state[None])[0]


def toy_observations(states: np.ndarray) -> np.ndarray:
    return (states / np.array([np.pi, np.pi, SPEED, SPEED])).astype(np.float32)


def toy_states(observations: np.ndarray) -> np.ndarray:
    return observations * np.array([np.pi, np.pi, SPEED, SPEED], dtype=np.float32)


def toy_setup(ax):
    ax.set_xlim(-2.2, 2.2)
    ax.set_ylim(-2.2, 2.2)
    (arms,) = ax.plot([], [], "o-")
    label = ax.text(-2.1, 2.1, "", va="top", fontsize=7)

    def draw(pose, action, caption):
        theta1, theta2 = pose
        elbow = np.array([np.sin(theta1), -np.cos(theta1)])
        tip = elbow + [np.sin(theta1 + theta2), -np.cos(theta1 + theta2)]
        arms.set_data([0, elbow[0], tip[0]], [0, elbow[1], tip[1]])
        label.set_text(caption)
        drawn.append((pose, action, caption))
        return arms, label
    return draw


drawn: list = []  # every frame the toy's drawing drew: (pose, action, caption)


TOY = EnvRecord(TOY_ID, action_names=("push left", "push right"),
                angles=JointAngles(toy_observations, toy_states, velocity_bounds=(SPEED, SPEED)),
                drawing=Drawing(pose=lambda env: tuple(env.envs[0].unwrapped.state[:2]), setup=toy_setup,
                                figsize=(3.0, 3.0)))


@pytest.fixture
def toy():
    """The toy env registered with Gymnasium and its record with zenrl, for one test."""
    gym.register(TOY_ID, entry_point=TwoJoints, max_episode_steps=40, reward_threshold=-10.0)
    register_env_record(TOY)
    yield TOY
    RECORDS.pop(TOY_ID, None)
    gym.registry.pop(TOY_ID, None)


@pytest.mark.slow
def test_a_toy_env_with_a_record_gets_its_maps_and_animation(toy, tmp_path):
    run = zenrl.train(algo="ppo", env_id=TOY_ID, mode="inprocess", steps=512, eval_episodes=1, progress_every=0,
                      run_dir=str(tmp_path / "run"), quiet=True)
    agent = run.agent()

    maps = zenrl.plots.angle_maps(agent, v1=1.0, v2=-0.5, resolution=9)
    theta = np.linspace(-np.pi, np.pi, 9)
    at = toy_observations(np.array([[theta[2], theta[7], 1.0, -0.5]]))
    np.testing.assert_allclose(maps["probs"][2, 7], agent.describe(at)["probs"][0], rtol=1e-5)
    fig = zenrl.plots.maps(agent, v1=1.0, v2=-0.5, resolution=9)
    titles = [ax.get_title() for ax in fig.axes if ax.images]
    assert "pi(push left | s)" in titles and "pi(push right | s)" in titles and "greedy action" in titles
    bar = next(ax for ax in fig.axes if [t.get_text() for t in ax.get_yticklabels()] == ["push left", "push right"])
    assert bar is not None
    fig.savefig(tmp_path / "maps.png")
    assert Image.open(tmp_path / "maps.png").size[0] > 500
    assert zenrl.plots.velocity_bounds(agent) == (SPEED, SPEED)
    grid = zenrl.plots.velocity_grid(agent, v1s=(0.0, 1.0), v2s=(0.0,), resolution=9)
    assert sum(1 for ax in grid.axes if ax.images) == 4

    visited = zenrl.plots.visited_states(run)
    assert [ax.get_xlabel() for ax in visited.axes[12:16]] == ["theta1 (rad)", "theta2 (rad)", "dtheta1 (rad/s)",
                                                               "dtheta2 (rad/s)"]
    assert max(ax.get_xlim()[1] for ax in visited.axes[12:14]) > 1.5  # angles in radians, not obs / pi

    drawn.clear()
    result = zenrl.render(agent, tmp_path / "toy.gif", max_steps=12)
    gif = Image.open(result.path)
    assert 3 <= gif.n_frames == result.frames <= 13 and gif.size == (240, 240)  # 3 x 3 inches at 80 dpi
    poses = [pose for pose, _, _ in drawn]
    assert len({tuple(np.round(pose, 6)) for pose in poses}) > 1  # the arms moved
    assert any("action: push" in caption for _, _, caption in drawn)
