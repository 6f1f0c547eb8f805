"""Every figure of a run, as a function that returns a ``matplotlib.figure.Figure``.

    run = zenrl.Run("runs/ppo-seed0-...")
    zenrl.plots.learning_curve(run)              # returns over env steps and wall time
    zenrl.plots.maps(run.agent(), v1=0, v2=0)    # Q / pi / V / greedy action over the two joint angles
    fig.savefig("maps.png")                      # or let a notebook show it

The figures are made without pyplot, so this module never selects a backend and keeps no global
figure state: a notebook shows a returned figure inline, and ``zenrl plot`` saves each one. Every
map is one batched forward pass of the networks over a theta1 x theta2 grid in [-pi, pi]^2 at fixed
angular velocities; ``angle_maps`` returns the arrays themselves.
"""
from __future__ import annotations

import matplotlib
import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from zenrl.actors.envs import env_info
from zenrl.algos import ALGORITHMS
from zenrl.api import Agent, Run

ACTION_NAMES = ("torque -1", "torque 0", "torque +1")  # Acrobot-v1's three actions
ACROBOT_VELOCITY_BOUNDS = (4 * np.pi, 9 * np.pi)  # Acrobot-v1's |dtheta1|, |dtheta2| limits
MAX_PAIR_DIMS = 8  # a pair plot of more observation dimensions has panels too small to read
# metrics.csv's columns that are not learning curves, beside an algorithm's own count_metrics
COUNTERS = {"kind", "wall_s", "env_steps", "updates", "weights_version", "episode_return", "episode_length",
            "eval_mean", "eval_std"}


def has_angle_maps(env_id: str) -> bool:
    """Whether the maps over the two joint angles apply: Acrobot's observation is cos, sin of both angles
    and both angular velocities."""
    return "Acrobot" in env_id and env_info(env_id).obs_dim == 6


def _agent(source: Run | Agent) -> Agent:
    agent = source.agent() if isinstance(source, Run) else source
    if not has_angle_maps(agent.cfg.env_id):
        raise ValueError(f"the maps are drawn over Acrobot's two joint angles; this run is on {agent.cfg.env_id}")
    return agent


# --- maps over the joint angles ---------------------------------------------------

def angle_grid(resolution: int, v1: float, v2: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """theta1 (rows) x theta2 (columns) in [-pi, pi]^2, and the (R*R, 6) Acrobot observations there."""
    angles = np.linspace(-np.pi, np.pi, resolution)
    theta1, theta2 = np.meshgrid(angles, angles, indexing="ij")
    obs = np.stack([np.cos(theta1), np.sin(theta1), np.cos(theta2), np.sin(theta2),
                    np.full_like(theta1, v1), np.full_like(theta1, v2)], axis=-1).reshape(-1, 6)
    return theta1, theta2, obs.astype(np.float32)


def angle_maps(source: Run | Agent, v1: float = 0.0, v2: float = 0.0, resolution: int = 101) -> dict[str, np.ndarray]:
    """Everything the policy (and critic) define over the grid, as (R, R) or (R, R, A) arrays, with the
    grid's ``theta1`` and ``theta2``."""
    if not (np.isfinite(v1) and np.isfinite(v2)):
        raise ValueError(f"the maps' velocities must be finite numbers, got v1={v1}, v2={v2}")
    theta1, theta2, obs = angle_grid(resolution, v1, v2)
    described = _agent(source).describe(obs)
    maps = {k: v.reshape(*theta1.shape, *v.shape[1:]) for k, v in described.items()}
    return {"theta1": theta1, "theta2": theta2, **maps}


def map_panels(maps: dict[str, np.ndarray]) -> list[tuple[str, np.ndarray, dict]]:
    """(title, (R, R) values, panel options) for each map this algorithm has. Panels of one quantity
    (every action's Q, every action's probability) share one colour scale, so they can be compared.

    DQN's three Q maps look alike: the state's value dominates them. Q(s, a) - max_b Q(s, b), the
    advantage of each action against the greedy one, is 0 where the action is greedy and shows by how
    much the others lose: that is what decides the greedy action."""
    panels = []
    if "q" in maps:
        q = maps["q"]
        q_range = (float(q.min()), float(q.max()))
        advantage = q - q.max(axis=-1, keepdims=True)
        a_range = (min(float(advantage.min()), -1e-6), 0.0)
        panels += [(f"Q(s, {name})", q[..., a], {"label": "Q", "clim": q_range}) for a, name in enumerate(ACTION_NAMES)]
        panels += [(f"Q(s, {name}) - max_b Q(s, b)", advantage[..., a], {"label": "advantage", "cmap": "Blues_r",
                                                                          "clim": a_range})
                   for a, name in enumerate(ACTION_NAMES)]
    if "probs" in maps:
        probs = maps["probs"]
        panels += [(f"pi({name} | s)", probs[..., a], {"label": "probability", "cmap": "magma", "clim": (0.0, 1.0)})
                   for a, name in enumerate(ACTION_NAMES)]
        entropy = -(probs * np.log(np.clip(probs, 1e-12, 1.0))).sum(axis=-1)
        panels.append(("entropy of pi(. | s)", entropy, {"label": "nats", "cmap": "cividis",
                                                          "clim": (0.0, float(np.log(probs.shape[-1])))}))
    if "value" in maps:
        panels.append(("max_a Q(s, a)" if "q" in maps else "V(s)", maps["value"], {"label": "value"}))
    panels.append(("greedy action", maps["greedy"], {"discrete": True}))
    return panels


def grid_shape(panels: int, max_cols: int = 4) -> tuple[int, int]:
    """(rows, cols) with at most ``max_cols`` columns and as few empty slots as that allows."""
    rows = -(-panels // max_cols)
    return rows, -(-panels // rows)


def draw_map(fig: Figure, ax, values: np.ndarray, title: str, cmap: str = "viridis", label: str = "",
             discrete: bool = False, clim: tuple[float, float] | None = None):
    """One map panel with its colour bar; returns the image, whose data a redraw replaces."""
    extent = (-np.pi, np.pi, -np.pi, np.pi)
    if discrete:
        image = ax.imshow(values.T, origin="lower", extent=extent, aspect="auto", vmin=-0.5,
                          vmax=len(ACTION_NAMES) - 0.5,
                          cmap=matplotlib.colormaps["coolwarm"].resampled(len(ACTION_NAMES)))
        bar = fig.colorbar(image, ax=ax, ticks=range(len(ACTION_NAMES)))
        bar.ax.set_yticklabels(ACTION_NAMES)
    else:
        image = ax.imshow(values.T, origin="lower", extent=extent, cmap=cmap, aspect="auto")
        if clim is not None:
            image.set_clim(*clim)
        fig.colorbar(image, ax=ax, label=label)
    ax.set_title(title)
    ax.set_xlabel("theta1 (rad), 0: link 1 hangs down")
    ax.set_ylabel("theta2 (rad), to link 1")
    return image


def map_note(agent: Agent) -> str:
    """What a map's numbers are, said on the figure: a value is a discounted return, far smaller in size
    than an episode's return, and the angles are those of Acrobot's observation."""
    gamma = agent.config.get("gamma")
    discounted = f"values are discounted returns (gamma {gamma:g}), not episode returns; " if gamma else ""
    return (f"{discounted}theta1 = 0: the first link hangs straight down; theta2 = 0: the second link "
            "continues the first")


def maps(source: Run | Agent, v1: float = 0.0, v2: float = 0.0, resolution: int = 101) -> Figure:
    """Q of each action and max_a Q (DQN), or each action's probability and V (policy gradient), and the
    greedy action, over theta1 x theta2 at the angular velocities ``v1``, ``v2`` (rad/s)."""
    agent = _agent(source)
    panels = map_panels(angle_maps(agent, v1, v2, resolution))
    rows, cols = grid_shape(len(panels))
    fig = Figure(figsize=(4.6 * cols, 3.8 * rows), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False)
    for ax, (title, values, options) in zip(axes.flat, panels):
        draw_map(fig, ax, values, title, **options)
    for ax in axes.flat[len(panels):]:
        ax.axis("off")
    fig.suptitle(f"{agent.title}\nangular velocities dtheta1 = {v1:g}, dtheta2 = {v2:g} rad/s\n{map_note(agent)}")
    return fig


def velocity_grid(source: Run | Agent, v1s=(-4.0, 0.0, 4.0), v2s=(-8.0, 0.0, 8.0), resolution: int = 61) -> Figure:
    """The value and the greedy action at each (dtheta1, dtheta2) pair: the headless explorer. The value
    panels share one colour scale."""
    agent = _agent(source)
    grid = {(v1, v2): angle_maps(agent, v1, v2, resolution) for v1 in v1s for v2 in v2s}
    has_value = "value" in next(iter(grid.values()))
    label = "value" if has_value else "max_a pi(a|s)"
    values = {key: m["value"] if has_value else m["probs"].max(axis=-1) for key, m in grid.items()}
    clim = (min(float(v.min()) for v in values.values()), max(float(v.max()) for v in values.values()))
    fig = Figure(figsize=(4.2 * 2 * len(v2s), 3.4 * len(v1s)), layout="constrained")
    axes = fig.subplots(len(v1s), 2 * len(v2s), squeeze=False)
    for i, v1 in enumerate(v1s):
        for j, v2 in enumerate(v2s):
            draw_map(fig, axes[i, 2 * j], values[v1, v2], f"{label}, v = ({v1:g}, {v2:g})", label=label, clim=clim)
            draw_map(fig, axes[i, 2 * j + 1], grid[v1, v2]["greedy"], f"greedy, v = ({v1:g}, {v2:g})", discrete=True)
    fig.suptitle(f"{agent.title}: maps at a grid of angular velocities (rad/s)\n{map_note(agent)}")
    return fig


# --- curves --------------------------------------------------------------------------

def _rows(metrics: pd.DataFrame, kind: str) -> pd.DataFrame:
    return metrics[metrics["kind"] == kind] if len(metrics) else metrics


def learning_curve(run: Run, window: int = 100) -> Figure:
    """Every episode's return (faint) and its rolling mean over ``window`` episodes (bold), the greedy
    evaluations of --eval-every, and the solve line, against env steps and against wall seconds."""
    if window < 1:
        raise ValueError(f"window must be >= 1 episode, got {window}")
    metrics = run.metrics
    episodes, evaluations = _rows(metrics, "episode"), _rows(metrics, "eval")
    threshold = env_info(run.config["env_id"]).reward_threshold
    fig = Figure(figsize=(13, 4.5), layout="constrained")
    axes = fig.subplots(1, 2)
    for ax, x, label in ((axes[0], "env_steps", "env steps"), (axes[1], "wall_s", "wall time (s)")):
        if len(episodes):
            ax.plot(episodes[x], episodes["episode_return"], color="tab:blue", alpha=0.15, lw=0.6,
                    label="episode return")
            # Drawn bold only once its window is full: the mean of the first few episodes swings widely
            rolling = episodes["episode_return"].rolling(window, min_periods=1).mean().to_numpy()
            xs, index = episodes[x].to_numpy(), np.arange(len(rolling))
            ax.plot(xs[index < window], rolling[index < window], color="tab:blue", lw=1.2, ls="--", alpha=0.6,
                    label=f"rolling mean, fewer than {window} episodes yet")
            ax.plot(xs[index >= window - 1], rolling[index >= window - 1], color="tab:blue", lw=2.2,
                    label=f"rolling mean ({window} episodes)")
        if len(evaluations):
            ax.errorbar(evaluations[x], evaluations["eval_mean"], yerr=evaluations["eval_std"], color="tab:orange",
                        marker="o", ms=4, lw=1.5, capsize=2, label="greedy evaluation (mean, std)")
        if threshold is not None:
            ax.axhline(threshold, color="tab:red", ls="--", lw=1.2, label=f"solved ({threshold:g})")
        ax.set_xlabel(label)
        ax.set_ylabel("return (undiscounted)")
        ax.grid(alpha=0.3)
    if not len(episodes):
        for ax in axes:
            ax.text(0.5, 0.5, "no finished episode yet", transform=ax.transAxes, ha="center", color="gray")
    axes[0].legend(loc="best", fontsize=8)
    fig.suptitle(f"Learning curve: {run.title}")
    return fig


def training_columns(metrics: pd.DataFrame, algo: str) -> list[str]:
    updates = _rows(metrics, "update")
    skip = COUNTERS | set(ALGORITHMS[algo].count_metrics if algo in ALGORITHMS else ())  # a run of an unregistered one
    return [c for c in metrics.columns if c not in skip and len(updates) and updates[c].notna().any()]


def training_curves(run: Run) -> Figure:
    """Whatever the algorithm logs per update (loss terms, entropy, approximate KL, clip fraction, mean Q,
    epsilon, policy lag) against env steps."""
    metrics = run.metrics
    updates, columns = _rows(metrics, "update"), training_columns(metrics, run.config["algo"])
    cols = min(3, max(1, len(columns)))
    rows = max(1, -(-len(columns) // cols))
    fig = Figure(figsize=(5 * cols, 3.2 * rows), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False)
    for ax, column in zip(axes.flat, columns):
        ax.plot(updates["env_steps"], updates[column], lw=0.8)
        ax.set_title(column)
        ax.set_xlabel("env steps")
        ax.set_ylabel(column)
        ax.grid(alpha=0.3)
    for ax in axes.flat[len(columns):]:
        ax.axis("off")
    fig.suptitle(f"Training curves: {run.title}")
    return fig


# --- visited states --------------------------------------------------------------------

def acrobot_states(observations: np.ndarray) -> np.ndarray:
    """(n, 4) theta1, theta2, dtheta1, dtheta2 from Acrobot observations."""
    return np.stack([np.arctan2(observations[:, 1], observations[:, 0]),
                     np.arctan2(observations[:, 3], observations[:, 2]), observations[:, 4], observations[:, 5]], 1)


def visited_states(run: Run, v1: float = 0.0, v2: float = 0.0, max_points: int = 5000) -> Figure:
    """A pair plot over a uniform sample of every state the actors visited. For Acrobot its axes are
    theta1, theta2 and both angular velocities, with the maps' velocity slice (``v1``, ``v2``) in red:
    where a map lies outside the cloud, the network is extrapolating. For any other env they are the
    observation's own dimensions."""
    visited = run.visited
    if visited is None or not len(visited["observations"]):
        raise FileNotFoundError(f"{run.run_dir}: no visited.npz, or it is empty")
    observations = visited["observations"]
    acrobot = has_angle_maps(run.config["env_id"])
    if acrobot:
        states = acrobot_states(observations)
        names = ("theta1 (rad)", "theta2 (rad)", "dtheta1 (rad/s)", "dtheta2 (rad/s)")
        slice_at = {2: v1, 3: v2}
    else:
        states = observations[:, :MAX_PAIR_DIMS]
        names = tuple(f"obs[{i}]" for i in range(states.shape[1]))
        slice_at = {}
    if len(states) > max_points:
        states = states[np.random.default_rng(0).choice(len(states), max_points, replace=False)]
    dims = states.shape[1]
    fig = Figure(figsize=(3.25 * dims + 0.5, 3.0 * dims + 0.5), layout="constrained")
    axes = fig.subplots(dims, dims, squeeze=False)
    for i in range(dims):
        for j in range(dims):
            ax = axes[i, j]
            if i == j:
                ax.hist(states[:, i], bins=50, color="tab:blue", alpha=0.8)
                if i in slice_at:
                    ax.axvline(slice_at[i], color="tab:red", lw=1.2)
            else:
                ax.scatter(states[:, j], states[:, i], s=1, alpha=0.25, color="tab:blue", rasterized=True)
                if j in slice_at:
                    ax.axvline(slice_at[j], color="tab:red", lw=1.0)
                if i in slice_at:
                    ax.axhline(slice_at[i], color="tab:red", lw=1.0)
            if i == dims - 1:
                ax.set_xlabel(names[j])
            if j == 0:
                ax.set_ylabel(names[i])
    shown = f"({len(states):,} of a uniform sample of {int(visited['seen']):,}): {run.title}"
    fig.suptitle(f"States visited in training {shown}" + (f"\nred: the maps' velocity slice (dtheta1 = {v1:g}, "
                                                           f"dtheta2 = {v2:g})" if acrobot else ""))
    return fig


__all__ = ["angle_maps", "has_angle_maps", "learning_curve", "maps", "training_curves", "velocity_grid",
           "visited_states"]
