"""Acrobot-v1's record: zenrl's batched NumPy env, its three torques, its observation's two joint
angles, and its frame drawn from the physical state (two links from a fixed pivot)."""
from __future__ import annotations

import dataclasses

import numpy as np
from gymnasium.envs.classic_control.acrobot import AcrobotEnv

from .acrobot import ENV_ID, AcrobotVectorEnv, acrobot_angles, acrobot_observation
from .env_record import Drawing, EnvRecord, JointAngles


def acrobot_pose(env: AcrobotVectorEnv) -> tuple[float, float]:
    """theta1, theta2 of a one-env AcrobotVectorEnv."""
    return env.state[0, 0], env.state[0, 1]


def acrobot_setup(ax):
    """The goal line and the pivot; returns ``draw(pose, action, caption)``: the links, the torque as an
    arrow at the elbow, the caption."""
    ax.set_xlim(-2.3, 2.3)
    ax.set_ylim(-2.3, 2.6)
    ax.set_aspect("equal")
    # The goal line, labelled at its end rather than by a legend, which would cover the tip's swing
    ax.axhline(1.0, color="tab:red", ls="--", lw=1)
    ax.text(2.25, 1.05, "goal: tip above this line", color="tab:red", fontsize=7, ha="right", va="bottom")
    ax.plot([0], [0], marker="s", color="black", markersize=7, zorder=3)  # the pivot, fixed
    (links,) = ax.plot([], [], "o-", lw=4, color="tab:blue", markersize=6)
    torque = ax.annotate("", xy=(0, 0), xytext=(0, 0), arrowprops={"arrowstyle": "->", "color": "tab:orange",
                                                                   "lw": 2.5})
    label = ax.text(-2.2, 2.5, "", fontsize=8, va="top", family="monospace")
    ax.set_xticks([])
    ax.set_yticks([])

    def draw(pose, action: int | None, caption: str):
        theta1, theta2 = pose
        elbow = (np.sin(theta1), -np.cos(theta1))  # link lengths 1 m, pivot at the origin
        tip = (elbow[0] + np.sin(theta1 + theta2), elbow[1] - np.cos(theta1 + theta2))
        links.set_data([0, elbow[0], tip[0]], [0, elbow[1], tip[1]])
        # The torque acts at the elbow joint: an arrow across the lower link, its sign the direction
        sign = 0 if action is None else action - 1
        normal = np.array([np.cos(theta1 + theta2), np.sin(theta1 + theta2)])
        start = np.array(elbow) + 0.35 * (np.array(tip) - np.array(elbow))
        torque.set_position(tuple(start))  # the arrow's tail
        torque.xy = tuple(start + 0.45 * sign * normal)  # its head
        torque.set_visible(sign != 0)
        label.set_text(caption)
        return links, torque, label
    return draw


ACROBOT = EnvRecord(
    "Acrobot-v1", vector_env=AcrobotVectorEnv, action_names=("torque -1", "torque 0", "torque +1"),
    angles=JointAngles(observations=lambda states: acrobot_observation(states.T), states=acrobot_angles,
                       velocity_bounds=(AcrobotEnv.MAX_VEL_1, AcrobotEnv.MAX_VEL_2),
                       axis_labels=("theta1 (rad), 0: link 1 hangs down", "theta2 (rad), to link 1"),
                       note="theta1 = 0: the first link hangs straight down; theta2 = 0: the second link "
                            "continues the first"),
    drawing=Drawing(acrobot_pose, acrobot_setup, figsize=(4.5, 5.0)), reward_range=AcrobotVectorEnv.reward_range)


def acrobot_observed(env_id: str) -> EnvRecord:
    """The record of an env with Acrobot's observation and actions that Gymnasium makes and draws as any
    env (a wrapped Acrobot registered under an id of its own): its maps, without the batched env."""
    return dataclasses.replace(ACROBOT, env_id=env_id, vector_env=None, drawing=None, reward_range=None)


ZENRL_ACROBOT = acrobot_observed(ENV_ID)  # Gymnasium's AcrobotEnv under zenrl's vector entry point
