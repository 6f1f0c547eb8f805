"""What ``zenrl plot``, ``zenrl explore`` and ``zenrl render`` do with the figures of ``zenrl.plots``:
save them as PNGs, show the maps in a window with velocity sliders, animate greedy episodes.

    run = zenrl.Run("runs/ppo-seed0-...")
    plot_run(run, out_dir)                      # every PNG below
    explore(run.agent())                        # a window (pyplot, so the command picks the backend)

``run_figures`` is what the three commands do with their flags.
"""
from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import NamedTuple

import matplotlib
import matplotlib.pyplot as plt
import numpy as np
from matplotlib import animation

from zenrl import api, plots
from zenrl.actors.acrobot import AcrobotVectorEnv
from zenrl.actors.envs import EVAL_SEED_OFFSET
from zenrl.algos import ConfigError
from zenrl.api import Agent, Run
from zenrl.launch.errors import TrainingError
from zenrl.launch.rundir import check_run_dir
from zenrl.learner.checkpoints import CHECKPOINT
from zenrl.plots import ACTION_NAMES

DPI = 100
WINDOW_INCHES = (13.5, 9.0)  # the explorer fits a 1400 x 1000 screen at 100 dpi, frame and all


def explore(agent: Agent, show: bool = True, resolution: int = 61):
    """A window with sliders for the two angular velocities that redraws every map as they move.
    Returns (figure, sliders, redraw) so a test can move a slider headless."""
    from matplotlib.widgets import Slider
    maps = plots.angle_maps(agent, 0.0, 0.0, resolution)
    panels = plots.map_panels(maps)
    rows, cols = plots.grid_shape(len(panels))
    scale = min(1.0, WINDOW_INCHES[0] / (4.6 * cols), (WINDOW_INCHES[1] - 1.2) / (3.8 * rows))
    fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols * scale, 3.8 * rows * scale + 1.2), squeeze=False)
    fig.subplots_adjust(left=0.06, right=0.94, top=0.9, bottom=0.2, hspace=0.5, wspace=0.6)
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


def animation_writer(out: Path, fps: int):
    """The writer for ``out``'s format, refused before any work when it cannot be written here."""
    suffix = Path(out).suffix.lower()
    check_run_dir(Path(os.path.abspath(out)).parent, flag="--out's folder")  # the run directory's own check
    if suffix == ".gif":
        return animation.PillowWriter(fps=fps)
    if suffix == ".mp4":
        if not animation.writers.is_available("ffmpeg"):
            raise ValueError(f"--out {out}: an MP4 needs ffmpeg, which is not installed here (apt-get install "
                             "ffmpeg); a .gif needs nothing")
        return animation.FFMpegWriter(fps=fps)
    raise ValueError(f"--out {out}: give a .gif or an .mp4 file")


def render_episodes(agent: Agent, out: Path, episodes: int = 1, seed: int = 0, max_steps: int = 500,
                    fps: int = 15) -> dict:
    """Greedy episodes as an animation: Acrobot drawn from its physical state, any other env from
    Gymnasium's own ``rgb_array`` rendering; each frame says the action taken and the return so far."""
    writer = animation_writer(out, fps)
    if agent.cfg.env_id == "Acrobot-v1":
        frames, returns = acrobot_frames(agent, episodes, seed, max_steps)
        fig, draw = acrobot_drawing(agent, frames, episodes)
    else:
        frames, returns = rgb_frames(agent, episodes, seed, max_steps)
        fig, draw = image_drawing(agent, frames, episodes)
    print(f"zenrl render: drawing {len(frames)} frames ...", file=sys.stderr, flush=True)
    movie = animation.FuncAnimation(fig, draw, frames=len(frames), blit=True)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    movie.save(out, writer=writer, dpi=80)
    plt.close(fig)
    return {"path": str(out), "frames": len(frames), "returns": returns}


class Frame(NamedTuple):
    episode: int
    step: int
    total: float  # the return so far
    action: int | None  # the action taken from here (None at an episode's last frame)
    picture: object  # (theta1, theta2) for Acrobot, an RGB array for any other env


def acrobot_frames(agent: Agent, episodes: int, seed: int, max_steps: int) -> tuple[list[Frame], list[float]]:
    env = AcrobotVectorEnv(1)
    frames, returns = [], []
    for episode in range(episodes):
        obs, _ = env.reset(seed=EVAL_SEED_OFFSET + seed * 1000 + episode)
        total, step, done = 0.0, 0, False
        while not done:
            action = agent.predict(obs[0])
            frames.append(Frame(episode, step, total, action, (env.state[0, 0], env.state[0, 1])))
            obs, reward, terminated, truncated, _ = env.step(np.array([action]))
            total, step = total + float(reward[0]), step + 1
            done = bool(terminated[0] or truncated[0]) or step >= max_steps
        # the final pose: autoreset happens on the next step
        frames.append(Frame(episode, step, total, None, (env.state[0, 0], env.state[0, 1])))
        returns.append(total)
    return frames, returns


def rgb_frames(agent: Agent, episodes: int, seed: int, max_steps: int) -> tuple[list[Frame], list[float]]:
    import gymnasium as gym
    try:
        env = gym.make(agent.cfg.env_id, render_mode="rgb_array")
    except gym.error.DependencyNotInstalled as exc:
        raise ValueError(f"zenrl render: {agent.cfg.env_id} draws itself with a package that is not installed "
                         f"({' '.join(str(exc).split())}); pip install 'zenrl[render]'") from None
    frames, returns = [], []
    for episode in range(episodes):
        obs, _ = env.reset(seed=EVAL_SEED_OFFSET + seed * 1000 + episode)
        total, step, done = 0.0, 0, False
        while not done:
            action = agent.predict(obs)
            frames.append(Frame(episode, step, total, action, env.render()))
            obs, reward, terminated, truncated, _ = env.step(action)
            total, step = total + float(reward), step + 1
            done = terminated or truncated or step >= max_steps
        frames.append(Frame(episode, step, total, None, env.render()))
        returns.append(total)
    env.close()
    return frames, returns


def caption(frame: Frame, episodes: int, action_names) -> str:
    action = "-" if frame.action is None else action_names[frame.action]
    return (f"episode {frame.episode + 1}/{episodes}  step {frame.step}\naction: {action}\n"
            f"return {frame.total:.0f}")


def acrobot_drawing(agent: Agent, frames: list[Frame], episodes: int):
    fig, ax = plt.subplots(figsize=(4.5, 5.0))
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
    ax.set_title(f"{agent.algo}, greedy policy ({agent.env_steps:,} env steps)", fontsize=9)
    ax.set_xticks([])
    ax.set_yticks([])

    def draw(i):
        frame = frames[i]
        theta1, theta2 = frame.picture
        elbow = (np.sin(theta1), -np.cos(theta1))  # link lengths 1 m, pivot at the origin
        tip = (elbow[0] + np.sin(theta1 + theta2), elbow[1] - np.cos(theta1 + theta2))
        links.set_data([0, elbow[0], tip[0]], [0, elbow[1], tip[1]])
        # The torque acts at the elbow joint: an arrow across the lower link, its sign the direction
        sign = 0 if frame.action is None else frame.action - 1
        normal = np.array([np.cos(theta1 + theta2), np.sin(theta1 + theta2)])
        start = np.array(elbow) + 0.35 * (np.array(tip) - np.array(elbow))
        torque.set_position(tuple(start))  # the arrow's tail
        torque.xy = tuple(start + 0.45 * sign * normal)  # its head
        torque.set_visible(sign != 0)
        label.set_text(caption(frame, episodes, ACTION_NAMES))
        return links, torque, label
    return fig, draw


def image_drawing(agent: Agent, frames: list[Frame], episodes: int):
    first = frames[0].picture
    height, width = first.shape[:2]
    fig, ax = plt.subplots(figsize=(width / 100, height / 100 + 0.4))
    image = ax.imshow(first)
    ax.set_axis_off()
    ax.set_title(f"{agent.algo} on {agent.cfg.env_id}, greedy policy", fontsize=9)
    label = ax.text(8, 8, "", fontsize=8, va="top", family="monospace", color="black",
                    bbox={"facecolor": "white", "alpha": 0.7, "edgecolor": "none"})
    names = [f"action {a}" for a in range(agent.num_actions)]

    def draw(i):
        image.set_data(frames[i].picture)
        label.set_text(caption(frames[i], episodes, names))
        return image, label
    return fig, draw


# --- all of it ------------------------------------------------------------------------

def plot_run(run: Run, out_dir: Path, window: int = 100, v1: float = 0.0, v2: float = 0.0,
             velocity_grid: bool = False) -> list[Path]:
    """Every figure of ``zenrl.plots`` that applies to the run, saved as PNGs in ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    figures = {"learning_curve.png": lambda: plots.learning_curve(run, window),
               "training_curves.png": lambda: plots.training_curves(run)}
    if not (run.run_dir / CHECKPOINT).exists():
        print(f"zenrl plot: no maps: {run.run_dir} has no {CHECKPOINT} yet (the first one is written after "
              "--checkpoint-every seconds)", file=sys.stderr)
    elif plots.has_angle_maps(run.config["env_id"]):
        agent = run.agent()
        figures["maps.png"] = lambda: plots.maps(agent, v1, v2)
        if velocity_grid:
            figures["maps_velocity_grid.png"] = lambda: plots.velocity_grid(agent)
    else:
        print(f"zenrl plot: no maps: they are drawn over Acrobot's two joint angles, and this run is on "
              f"{run.config['env_id']}", file=sys.stderr)
    visited = run.visited
    if visited is not None and len(visited["observations"]):
        figures["visited_states.png"] = lambda: plots.visited_states(run, v1, v2)
    written = []
    for number, (name, make) in enumerate(figures.items(), start=1):
        print(f"zenrl plot: [{number}/{len(figures)}] {name} ...", file=sys.stderr, flush=True)
        written.append(save(make(), out_dir / name))
    (out_dir / "figures.json").write_text(json.dumps([str(p) for p in written], indent=2) + "\n")
    return written


def save(fig, out: Path) -> Path:
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=DPI, bbox_inches="tight")
    return out


# --- the commands -------------------------------------------------------------------------

def run_figures(args) -> None:
    """``zenrl plot``, ``zenrl explore`` or ``zenrl render`` (``args.command``) with its flags."""
    headless = not os.environ.get("DISPLAY") and sys.platform.startswith("linux")
    if args.command == "explore" and headless:
        raise TrainingError("zenrl explore needs a display; headless, use zenrl plot --velocity-grid")
    if args.command != "explore":
        matplotlib.use("Agg")  # these write files; only the command line chooses a backend, never zenrl itself
    try:
        if args.command == "render":
            if args.episodes < 1:
                raise ConfigError(f"--episodes must be > 0, got {args.episodes}")
            animation_writer(Path(args.out), fps=15)  # an MP4 without ffmpeg is refused before any work
            result = render_episodes(api.load(args.path), Path(args.out), args.episodes, args.seed)
            print(f"zenrl render: {result['frames']} frames of {args.episodes} greedy episode(s) (returns "
                  f"{', '.join(f'{r:.0f}' for r in result['returns'])}) -> {args.out}")
            return
        if args.command == "plot" and args.window < 1:
            raise ConfigError(f"--window must be at least 1 episode, got {args.window}")
        run = Run(args.run_dir)
        if args.command == "explore":
            explore(run.agent())
            return
        out = Path(args.out) if args.out else Path(args.run_dir) / "figures"
        for path in plot_run(run, out, args.window, args.v1, args.v2, args.velocity_grid):
            print(path)
    except OSError as exc:  # a missing run, an --out that is a file, a folder that cannot be made
        raise TrainingError(f"{exc.filename or ''}: {exc.strerror}" if exc.strerror else str(exc)) from None
