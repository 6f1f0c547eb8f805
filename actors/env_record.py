"""What zenrl knows of one env id beyond its Gymnasium registration, in one record: how its vector
envs are made, its actions' names, how its observation holds two joint angles (for the maps over
them), and how a frame of it is drawn (for the animation). ``zenrl.actors.envs.env_record`` looks a
record up; an env id without one of its own gets ``EnvRecord(env_id)``: Gymnasium's SyncVectorEnv,
numbered actions, no angle maps and Gymnasium's own ``rgb_array`` frames.

The figures, the animation and the notebook read only the record, so adding an env is one module
that builds its record and one ``register_env_record`` call. Drawing needs no matplotlib import
here: a record's drawing calls the methods of the Axes it is given.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode


@dataclass(frozen=True)
class JointAngles:
    """How an env's observation holds two joint angles theta1, theta2 in [-pi, pi] and their angular
    velocities: what the maps over the two angles need."""

    observations: Callable[[np.ndarray], np.ndarray]  # (n, 4) theta1, theta2, dtheta1, dtheta2 -> (n, D) float32
    states: Callable[[np.ndarray], np.ndarray]  # (n, D) observations -> (n, 4) theta1, theta2, dtheta1, dtheta2
    velocity_bounds: tuple[float, float]  # the largest |dtheta1|, |dtheta2| the env reaches
    axis_labels: tuple[str, str] = ("theta1 (rad)", "theta2 (rad)")  # of a map's axes
    note: str = ""  # what the angles' zeros are, said under a map figure's title


@dataclass(frozen=True)
class Drawing:
    """How a frame of an env is drawn from its state rather than by Gymnasium's ``rgb_array``
    rendering. The episodes are played on the record's vector env of one env (next-step autoreset, so
    the state after an episode's last step is still its own)."""

    pose: Callable[[gym.vector.VectorEnv], Any]  # what a frame keeps of that env's state
    # Draws what every frame shows into the Axes; returns ``draw(pose, action, caption)``, which draws one
    # frame (``action``: the action taken from there, None at an episode's end) and returns the artists it changed
    setup: Callable[[Any], Callable[[Any, int | None, str], tuple]]
    figsize: tuple[float, float]  # of the animation, in inches


@dataclass(frozen=True)
class EnvRecord:
    """One env id's record (see the module's docstring). ``vector_env(num_envs, autoreset_mode=...,
    **env_kwargs)`` makes its vector envs, None: Gymnasium's SyncVectorEnv; ``reward_range``: one step's
    (lowest, highest) reward where the vector env declares it and Gymnasium's env does not."""

    env_id: str
    vector_env: Callable[..., gym.vector.VectorEnv] | None = None
    action_names: tuple[str, ...] | None = None  # None: "action 0", "action 1", ...
    angles: JointAngles | None = None  # None: no maps over joint angles
    drawing: Drawing | None = None  # None: Gymnasium's rgb_array frames
    reward_range: tuple[float, float] | None = None

    def names(self, num_actions: int) -> tuple[str, ...]:
        """The names of the env's ``num_actions`` actions, as figures and captions show them."""
        return self.action_names or tuple(f"action {a}" for a in range(num_actions))

    def make_vector_env(self, num_envs: int, autoreset_mode=AutoresetMode.SAME_STEP,
                        env_kwargs: dict | None = None) -> gym.vector.VectorEnv:
        """``num_envs`` envs of the id as one vector env, each made with ``env_kwargs``."""
        env_kwargs = env_kwargs or {}
        if self.vector_env is not None:
            return self.vector_env(num_envs, autoreset_mode=autoreset_mode, **env_kwargs)
        return gym.make_vec(self.env_id, num_envs=num_envs, vectorization_mode="sync",
                            vector_kwargs={"autoreset_mode": autoreset_mode}, **env_kwargs)
