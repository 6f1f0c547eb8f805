"""The figures of a run: learning and training curves, value / Q / policy maps over the two joint
angles, visited states, maps at a grid of velocities, an interactive explorer and an episode GIF.

    run = load_run("runs/ppo-seed0-...")
    maps = angle_maps(run, v1=0.0, v2=0.0)      # one batched forward over the whole grid
    plot_run(run, out_dir)                      # every PNG below

Every map is a single forward pass of the saved networks over a theta1 x theta2 grid in [-pi, pi]^2
at fixed angular velocities; ``angle_maps`` returns the arrays so tests can check them against the
networks directly.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import NamedTuple

import matplotlib

matplotlib.use("Agg")  # files by default; explore() switches to an interactive backend itself

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import torch  # noqa: E402
from matplotlib import animation  # noqa: E402

from zenrl.actors.acrobot import AcrobotVectorEnv  # noqa: E402
from zenrl.actors.envs import EVAL_SEED_OFFSET, env_info  # noqa: E402
from zenrl.algos import TrainConfig, get_algorithm  # noqa: E402
from zenrl.learner.learner import CHECKPOINT, VISITED  # noqa: E402
from zenrl.learner.run_files import load_checkpoint  # noqa: E402
from zenrl.learner.visited import load_visited  # noqa: E402

from .options import config_from_dict  # noqa: E402

ACTION_NAMES = ("torque -1", "torque 0", "torque +1")  # Acrobot-v1's three actions
COUNTERS = {"kind", "wall_s", "env_steps", "updates", "weights_version", "episode_return", "episode_length",
            "gradient_steps", "replay_size"}
DPI = 100


class Run(NamedTuple):
    run_dir: Path
    cfg: TrainConfig
    metrics: pd.DataFrame
    policy: torch.nn.Module
    critic: torch.nn.Module | None
    env_steps: int
    visited: dict[str, np.ndarray] | None

    @property
    def title(self) -> str:
        return f"{self.cfg.algo} on {self.cfg.env_id}, seed {self.cfg.seed}, {self.env_steps:,} env steps"


def load_checkpoint_networks(path: Path) -> tuple[TrainConfig, torch.nn.Module, torch.nn.Module | None, int]:
    """The config, policy and (where the algorithm has one) critic of a checkpoint file."""
    checkpoint = load_checkpoint(path)
    cfg = config_from_dict(checkpoint["config"])
    info = env_info(cfg.env_id)
    learner = get_algorithm(cfg.algo).make_learner(cfg, info.obs_dim, info.num_actions)
    learner.load_state_dict(checkpoint["learner"])
    learner.policy.load_state_dict(checkpoint["policy"])
    return cfg, learner.policy.eval(), getattr(learner, "critic", None), int(checkpoint["counters"]["env_steps"])


def load_run(run_dir: str | Path) -> Run:
    run_dir = Path(run_dir)
    if not (run_dir / CHECKPOINT).exists():
        raise FileNotFoundError(f"{run_dir}: no {CHECKPOINT}; is it a zenrl run directory?")
    cfg, policy, critic, env_steps = load_checkpoint_networks(run_dir / CHECKPOINT)
    metrics = pd.read_csv(run_dir / "metrics.csv") if (run_dir / "metrics.csv").exists() else pd.DataFrame()
    visited = load_visited(run_dir / VISITED) if (run_dir / VISITED).exists() else None
    return Run(run_dir, cfg, metrics, policy, critic, env_steps, visited)


# --- maps over the joint angles ---------------------------------------------------

def angle_grid(resolution: int, v1: float, v2: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """theta1 (rows) x theta2 (columns) in [-pi, pi]^2, and the (R*R, 6) Acrobot observations there."""
    angles = np.linspace(-np.pi, np.pi, resolution)
    theta1, theta2 = np.meshgrid(angles, angles, indexing="ij")
    obs = np.stack([np.cos(theta1), np.sin(theta1), np.cos(theta2), np.sin(theta2),
                    np.full_like(theta1, v1), np.full_like(theta1, v2)], axis=-1).reshape(-1, 6)
    return theta1, theta2, obs.astype(np.float32)


@torch.no_grad()
def angle_maps(run: Run, v1: float = 0.0, v2: float = 0.0, resolution: int = 101) -> dict[str, np.ndarray]:
    """Every quantity the policy (and critic) define, over the grid: (R, R) or (R, R, A) arrays."""
    theta1, theta2, obs = angle_grid(resolution, v1, v2)
    batch = torch.as_tensor(obs)
    out = {k: v.numpy() for k, v in run.policy.describe(batch).items()}
    if run.critic is not None:
        out["value"] = run.critic(batch).numpy()
    shape = theta1.shape
    maps = {k: v.reshape(*shape, *v.shape[1:]) for k, v in out.items()}
    return {"theta1": theta1, "theta2": theta2, **maps}


def _map_panel(ax, maps, values, title, cmap="viridis", label="", discrete=False):
    extent = (-np.pi, np.pi, -np.pi, np.pi)
    if discrete:
        cmap = plt.get_cmap("coolwarm", len(ACTION_NAMES))
        image = ax.imshow(values.T, origin="lower", extent=extent, cmap=cmap, vmin=-0.5,
                          vmax=len(ACTION_NAMES) - 0.5, aspect="auto")
        bar = plt.colorbar(image, ax=ax, ticks=range(len(ACTION_NAMES)))
        bar.ax.set_yticklabels(ACTION_NAMES)
    else:
        image = ax.imshow(values.T, origin="lower", extent=extent, cmap=cmap, aspect="auto")
        plt.colorbar(image, ax=ax, label=label)
    ax.set_title(title)
    ax.set_xlabel("theta1 (rad)")
    ax.set_ylabel("theta2 (rad)")


def map_panels(maps: dict[str, np.ndarray]) -> list[tuple[str, np.ndarray, dict]]:
    """(title, (R, R) values, panel options) for each map this algorithm has."""
    panels = []
    if "q" in maps:
        panels += [(f"Q(s, {name})", maps["q"][..., a], {"label": "Q"}) for a, name in enumerate(ACTION_NAMES)]
    if "probs" in maps:
        panels += [(f"pi({name} | s)", maps["probs"][..., a], {"label": "probability", "cmap": "magma"})
                   for a, name in enumerate(ACTION_NAMES)]
    if "value" in maps:
        panels.append(("max_a Q(s, a)" if "q" in maps else "V(s)", maps["value"], {"label": "value"}))
    panels.append(("greedy action", maps["greedy"], {"discrete": True}))
    return panels


def plot_maps(run: Run, out: Path, v1: float, v2: float, resolution: int = 101) -> Path:
    maps = angle_maps(run, v1, v2, resolution)
    panels = map_panels(maps)
    cols = min(4, len(panels))
    rows = -(-len(panels) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols, 3.8 * rows), squeeze=False, layout="constrained")
    for ax, (title, values, options) in zip(axes.flat, panels):
        _map_panel(ax, maps, values, title, **options)
    for ax in axes.flat[len(panels):]:
        ax.axis("off")
    fig.suptitle(f"{run.title}\nangular velocities dtheta1 = {v1:g}, dtheta2 = {v2:g} rad/s")
    return _save(fig, out)


def plot_velocity_grid(run: Run, out: Path, v1s=(-4.0, 0.0, 4.0), v2s=(-8.0, 0.0, 8.0),
                       resolution: int = 61) -> Path:
    """The value and the greedy action at each (dtheta1, dtheta2) pair: the headless explorer."""
    fig, axes = plt.subplots(len(v1s), 2 * len(v2s), figsize=(4.2 * 2 * len(v2s), 3.4 * len(v1s)), squeeze=False,
                             layout="constrained")
    for i, v1 in enumerate(v1s):
        for j, v2 in enumerate(v2s):
            maps = angle_maps(run, v1, v2, resolution)
            value = maps["value"] if "value" in maps else maps["probs"].max(axis=-1)
            label = "value" if "value" in maps else "max_a pi(a|s)"
            _map_panel(axes[i, 2 * j], maps, value, f"{label}, v = ({v1:g}, {v2:g})", label=label)
            _map_panel(axes[i, 2 * j + 1], maps, maps["greedy"], f"greedy, v = ({v1:g}, {v2:g})", discrete=True)
    fig.suptitle(f"{run.title}: maps at a grid of angular velocities (rad/s)")
    return _save(fig, out)


# --- curves --------------------------------------------------------------------------

def plot_learning_curve(run: Run, out: Path, window: int = 100) -> Path:
    episodes = run.metrics[run.metrics["kind"] == "episode"] if len(run.metrics) else run.metrics
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.5), layout="constrained")
    threshold = env_info(run.cfg.env_id).reward_threshold
    for ax, x, label in ((axes[0], "env_steps", "env steps"), (axes[1], "wall_s", "wall time (s)")):
        if len(episodes):
            ax.plot(episodes[x], episodes["episode_return"], color="tab:blue", alpha=0.15, lw=0.6,
                    label="episode return")
            rolling = episodes["episode_return"].rolling(window, min_periods=1).mean()
            ax.plot(episodes[x], rolling, color="tab:blue", lw=2.2, label=f"rolling mean ({window} episodes)")
        if threshold is not None:
            ax.axhline(threshold, color="tab:red", ls="--", lw=1.2, label=f"solved ({threshold:g})")
        ax.set_xlabel(label)
        ax.set_ylabel("return (undiscounted)")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper left")
    fig.suptitle(f"Learning curve: {run.title}")
    return _save(fig, out)


def training_columns(metrics: pd.DataFrame) -> list[str]:
    updates = metrics[metrics["kind"] == "update"] if len(metrics) else metrics
    return [c for c in metrics.columns if c not in COUNTERS and len(updates) and updates[c].notna().any()]


def plot_training_curves(run: Run, out: Path) -> Path:
    updates = run.metrics[run.metrics["kind"] == "update"] if len(run.metrics) else run.metrics
    columns = training_columns(run.metrics)
    cols = min(3, max(1, len(columns)))
    rows = max(1, -(-len(columns) // cols))
    fig, axes = plt.subplots(rows, cols, figsize=(5 * cols, 3.2 * rows), squeeze=False, layout="constrained")
    for ax, column in zip(axes.flat, columns):
        ax.plot(updates["env_steps"], updates[column], lw=0.8)
        ax.set_title(column)
        ax.set_xlabel("env steps")
        ax.set_ylabel(column)
        ax.grid(alpha=0.3)
    for ax in axes.flat[len(columns):]:
        ax.axis("off")
    fig.suptitle(f"Training curves: {run.title}")
    return _save(fig, out)


# --- visited states --------------------------------------------------------------------

def visited_states(observations: np.ndarray) -> np.ndarray:
    """(n, 4) theta1, theta2, dtheta1, dtheta2 from Acrobot observations."""
    return np.stack([np.arctan2(observations[:, 1], observations[:, 0]),
                     np.arctan2(observations[:, 3], observations[:, 2]), observations[:, 4], observations[:, 5]], 1)


def plot_visited(run: Run, out: Path, v1: float, v2: float, max_points: int = 5000) -> Path:
    if run.visited is None or not len(run.visited["observations"]):
        raise FileNotFoundError(f"{run.run_dir}: no visited.npz, or it is empty")
    states = visited_states(run.visited["observations"])
    if len(states) > max_points:
        states = states[np.random.default_rng(0).choice(len(states), max_points, replace=False)]
    names = ("theta1 (rad)", "theta2 (rad)", "dtheta1 (rad/s)", "dtheta2 (rad/s)")
    slice_at = {2: v1, 3: v2}
    fig, axes = plt.subplots(4, 4, figsize=(13, 12), layout="constrained")
    for i in range(4):
        for j in range(4):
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
            if i == 3:
                ax.set_xlabel(names[j])
            if j == 0:
                ax.set_ylabel(names[i])
    fig.suptitle(f"States visited in training ({len(states):,} of a uniform sample of "
                 f"{int(run.visited['seen']):,}): {run.title}\nred: the maps' velocity slice "
                 f"(dtheta1 = {v1:g}, dtheta2 = {v2:g})")
    return _save(fig, out)


# --- interactive and animated -----------------------------------------------------------

def explore(run: Run, show: bool = True, resolution: int = 61):
    """A window with sliders for the two angular velocities that redraws every map as they move.
    Returns (figure, sliders, redraw) so a test can move a slider headless."""
    from matplotlib.widgets import Slider
    if show:
        plt.switch_backend("TkAgg" if matplotlib.get_backend().lower() == "agg" else matplotlib.get_backend())
    maps = angle_maps(run, 0.0, 0.0, resolution)
    panels = map_panels(maps)
    cols = min(4, len(panels))
    rows = -(-len(panels) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols, 3.8 * rows + 1.0), squeeze=False)
    fig.subplots_adjust(bottom=0.18, hspace=0.45, wspace=0.5)
    images = []
    for ax, (title, values, options) in zip(axes.flat, panels):
        _map_panel(ax, maps, values, title, **options)
        images.append(ax.images[0])
    for ax in axes.flat[len(panels):]:
        ax.axis("off")
    max_v1, max_v2 = 4 * np.pi, 9 * np.pi  # Acrobot-v1's velocity bounds
    sliders = (Slider(fig.add_axes((0.15, 0.07, 0.7, 0.025)), "dtheta1 (rad/s)", -max_v1, max_v1, valinit=0.0),
               Slider(fig.add_axes((0.15, 0.03, 0.7, 0.025)), "dtheta2 (rad/s)", -max_v2, max_v2, valinit=0.0))
    title = fig.suptitle(run.title)

    def redraw(_=None):
        new = map_panels(angle_maps(run, sliders[0].val, sliders[1].val, resolution))
        for image, (_, values, options) in zip(images, new):
            image.set_data(values.T)
            if not options.get("discrete"):
                image.set_clim(values.min(), values.max())
        title.set_text(f"{run.title}\ndtheta1 = {sliders[0].val:.2f}, dtheta2 = {sliders[1].val:.2f} rad/s")
        fig.canvas.draw_idle()
    for slider in sliders:
        slider.on_changed(redraw)
    if show:
        plt.show()
    return fig, sliders, redraw


def render_episodes(cfg: TrainConfig, policy, out: Path, episodes: int = 1, seed: int = 0,
                    max_steps: int = 500, fps: int = 15) -> dict:
    """Greedy Acrobot episodes drawn from the physical state, written as an animated GIF."""
    env = AcrobotVectorEnv(1)
    frames = []  # (episode, step, return so far, theta1, theta2)
    returns = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=EVAL_SEED_OFFSET + seed * 1000 + episode)
        total, step, done = 0.0, 0, False
        while not done:
            frames.append((episode, step, total, env.state[0, 0], env.state[0, 1]))
            action = policy.act(torch.as_tensor(obs), greedy=True).actions.numpy()
            obs, reward, terminated, truncated, _ = env.step(action)
            total, step = total + float(reward[0]), step + 1
            done = bool(terminated[0] or truncated[0]) or step >= max_steps
        frames.append((episode, step, total, env.state[0, 0], env.state[0, 1]))  # the final pose (autoreset
        returns.append(total)  # happens on the next step)
    fig, ax = plt.subplots(figsize=(4.5, 4.5))
    ax.set_xlim(-2.2, 2.2)
    ax.set_ylim(-2.2, 2.2)
    ax.set_aspect("equal")
    ax.axhline(1.0, color="tab:red", ls="--", lw=1, label="target height")
    ax.legend(loc="lower right", fontsize=8)
    (links,) = ax.plot([], [], "o-", lw=4, color="tab:blue", markersize=6)
    label = ax.text(-2.1, 1.95, "", fontsize=9, va="top")
    ax.set_title(f"{cfg.algo}, greedy policy")
    ax.set_xticks([])
    ax.set_yticks([])

    def draw(i):
        episode, step, total, theta1, theta2 = frames[i]
        elbow = (np.sin(theta1), -np.cos(theta1))  # link lengths 1 m, pivot at the origin
        tip = (elbow[0] + np.sin(theta1 + theta2), elbow[1] - np.cos(theta1 + theta2))
        links.set_data([0, elbow[0], tip[0]], [0, elbow[1], tip[1]])
        label.set_text(f"episode {episode + 1}/{episodes}\nstep {step}\nreturn {total:.0f}")
        return links, label
    movie = animation.FuncAnimation(fig, draw, frames=len(frames), blit=True)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    movie.save(out, writer=animation.PillowWriter(fps=fps), dpi=80)
    plt.close(fig)
    return {"gif": str(out), "frames": len(frames), "returns": returns}


# --- all of it ------------------------------------------------------------------------

def plot_run(run: Run, out_dir: Path, window: int = 100, v1: float = 0.0, v2: float = 0.0,
             velocity_grid: bool = False) -> list[Path]:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = [plot_learning_curve(run, out_dir / "learning_curve.png", window),
               plot_training_curves(run, out_dir / "training_curves.png"),
               plot_maps(run, out_dir / "maps.png", v1, v2)]
    if run.visited is not None and len(run.visited["observations"]):
        written.append(plot_visited(run, out_dir / "visited_states.png", v1, v2))
    if velocity_grid:
        written.append(plot_velocity_grid(run, out_dir / "maps_velocity_grid.png"))
    (out_dir / "figures.json").write_text(json.dumps([str(p) for p in written], indent=2) + "\n")
    return written


def _save(fig, out: Path) -> Path:
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=DPI, bbox_inches="tight")
    plt.close(fig)
    return out
