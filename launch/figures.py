"""What ``zenrl plot``, ``zenrl explore`` and ``zenrl render`` do with the figures of ``zenrl.plots``:
save them as PNGs, show the maps in a window with velocity sliders, animate greedy episodes.

    run = zenrl.Run("runs/ppo-seed0-...")
    plot_run(run, out_dir)                      # every PNG below
    explore(run.agent())                        # a window (pyplot, so the command picks the backend)
"""
from __future__ import annotations

import json
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import torch
from matplotlib import animation

from zenrl import plots
from zenrl.actors.acrobot import AcrobotVectorEnv
from zenrl.actors.envs import EVAL_SEED_OFFSET
from zenrl.api import Agent, Run

DPI = 100


def explore(agent: Agent, show: bool = True, resolution: int = 61):
    """A window with sliders for the two angular velocities that redraws every map as they move.
    Returns (figure, sliders, redraw) so a test can move a slider headless."""
    from matplotlib.widgets import Slider
    maps = plots.angle_maps(agent, 0.0, 0.0, resolution)
    panels = plots.map_panels(maps)
    cols = min(4, len(panels))
    rows = -(-len(panels) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols, 3.8 * rows + 1.0), squeeze=False)
    fig.subplots_adjust(bottom=0.18, hspace=0.45, wspace=0.5)
    images = [plots.draw_map(fig, ax, values, title, **options)
              for ax, (title, values, options) in zip(axes.flat, panels)]
    for ax in axes.flat[len(panels):]:
        ax.axis("off")
    max_v1, max_v2 = plots.ACROBOT_VELOCITY_BOUNDS
    sliders = (Slider(fig.add_axes((0.15, 0.07, 0.7, 0.025)), "dtheta1 (rad/s)", -max_v1, max_v1, valinit=0.0),
               Slider(fig.add_axes((0.15, 0.03, 0.7, 0.025)), "dtheta2 (rad/s)", -max_v2, max_v2, valinit=0.0))
    title = fig.suptitle(agent.title)

    def redraw(_=None):
        new = plots.map_panels(plots.angle_maps(agent, sliders[0].val, sliders[1].val, resolution))
        for image, (_, values, options) in zip(images, new):
            image.set_data(values.T)
            if not options.get("discrete"):
                image.set_clim(*options.get("clim", (values.min(), values.max())))
        title.set_text(f"{agent.title}\ndtheta1 = {sliders[0].val:.2f}, dtheta2 = {sliders[1].val:.2f} rad/s")
        fig.canvas.draw_idle()
    for slider in sliders:
        slider.on_changed(redraw)
    if show:
        plt.show()
    return fig, sliders, redraw


def render_episodes(agent: Agent, out: Path, episodes: int = 1, seed: int = 0,
                    max_steps: int = 500, fps: int = 15) -> dict:
    """Greedy Acrobot episodes drawn from the physical state, written as an animated GIF."""
    policy = agent.policy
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
    ax.set_title(f"{agent.algo}, greedy policy")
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
    """Every figure of ``zenrl.plots`` that applies to the run, saved as PNGs in ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    agent = run.agent()
    figures = {"learning_curve.png": lambda: plots.learning_curve(run, window),
               "training_curves.png": lambda: plots.training_curves(run),
               "maps.png": lambda: plots.maps(agent, v1, v2)}
    visited = run.visited
    if visited is not None and len(visited["observations"]):
        figures["visited_states.png"] = lambda: plots.visited_states(run, v1, v2)
    if velocity_grid:
        figures["maps_velocity_grid.png"] = lambda: plots.velocity_grid(agent)
    written = [save(make(), out_dir / name) for name, make in figures.items()]
    (out_dir / "figures.json").write_text(json.dumps([str(p) for p in written], indent=2) + "\n")
    return written


def save(fig, out: Path) -> Path:
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=DPI, bbox_inches="tight")
    return out
