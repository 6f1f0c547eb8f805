"""The states the actors visited in training (visited.npz), as a pair plot: over the two joint angles
and their velocities where the env's record says how its observation holds them, over the
observation's own dimensions elsewhere."""
from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from zenrl.actors.envs import env_record
from zenrl.panels import new_grid, panel_axes
from zenrl.runs import Run

MAX_PAIR_DIMS = 8  # a pair plot of more observation dimensions has panels too small to read


def visited_states(run: Run, v1: float = 0.0, v2: float = 0.0, max_points: int = 5000, ax=None) -> Figure:
    """A pair plot over a uniform sample of every state the actors visited. For an env of two joint angles
    (Acrobot) its axes are theta1, theta2 and both angular velocities, with the maps' velocity slice
    (``v1``, ``v2``: give the maps' own) in red: where a map lies outside the cloud, the network is
    extrapolating. For any other env they are the observation's own dimensions. ``ax``: at least D x D
    Axes of one figure (D = 4 for joint angles), row-major."""
    visited = run.visited
    if visited is None or not len(visited["observations"]):
        raise FileNotFoundError(f"{run.run_dir}: no visited.npz, or it is empty")
    observations = visited["observations"]
    joints = env_record(run.config["env_id"]).angles
    if joints is not None:
        states = joints.states(observations)
        names = ("theta1 (rad)", "theta2 (rad)", "dtheta1 (rad/s)", "dtheta2 (rad/s)")
        slice_at = {2: v1, 3: v2}
    else:
        states = observations[:, :MAX_PAIR_DIMS]
        names = tuple(f"obs[{i}]" for i in range(states.shape[1]))
        slice_at = {}
    if len(states) > max_points:
        states = states[np.random.default_rng(0).choice(len(states), max_points, replace=False)]
    dims = states.shape[1]
    fig, flat = panel_axes(ax, dims * dims, "visited_states", lambda: new_grid(
        dims, dims, (3.25 * dims + 0.5, 3.0 * dims + 0.5)))
    for i in range(dims):
        for j in range(dims):
            panel = flat[i * dims + j]
            if i == j:
                panel.hist(states[:, i], bins=50, color="tab:blue", alpha=0.8)
                if i in slice_at:
                    panel.axvline(slice_at[i], color="tab:red", lw=1.2)
            else:
                panel.scatter(states[:, j], states[:, i], s=1, alpha=0.25, color="tab:blue", rasterized=True)
                if j in slice_at:
                    panel.axvline(slice_at[j], color="tab:red", lw=1.0)
                if i in slice_at:
                    panel.axhline(slice_at[i], color="tab:red", lw=1.0)
            if i == dims - 1:
                panel.set_xlabel(names[j])
            if j == 0:
                panel.set_ylabel(names[i])
    if ax is None:
        shown = f"({len(states):,} of a uniform sample of {int(visited['seen']):,}): {run.title}"
        fig.suptitle(f"States visited in training {shown}" + (f"\nred: the maps' velocity slice (dtheta1 = {v1:g}, "
                                                               f"dtheta2 = {v2:g})" if joints is not None else ""))
    return fig
