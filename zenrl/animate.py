"""``zenrl.render``: greedy episodes of an agent as an animation, into a GIF or MP4 file or, in a
notebook, as an HTML animation with play controls.

    zenrl.render(agent, "episode.gif")     # a file (.mp4 needs ffmpeg); returns a Rendering
    zenrl.render(agent)                    # a notebook shows the returned Rendering as an animation

Acrobot is drawn from its physical state, any other env from Gymnasium's own ``rgb_array``
rendering; each frame says the action taken and the return so far. The figures are made without
pyplot, so no matplotlib backend is selected.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np
from matplotlib import animation
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from zenrl.actors.acrobot import AcrobotVectorEnv
from zenrl.actors.envs import EVAL_SEED_OFFSET
from zenrl.algos import ConfigError
from zenrl.api import Agent, Run
from zenrl.launch.rundir import check_run_dir

ACTION_NAMES = ("torque -1", "torque 0", "torque +1")  # Acrobot-v1's three actions
FILE_DPI = 80
HTML_DPI = 72  # every frame is embedded in the notebook: a smaller one keeps the notebook small


class Frame(NamedTuple):
    episode: int
    step: int
    total: float  # the return so far
    action: int | None  # the action taken from here (None at an episode's last frame)
    picture: object  # (theta1, theta2) for Acrobot, an RGB array for any other env


@dataclass
class Rendering:
    """What ``render`` made: the file's ``path`` (None for an HTML animation), the number of
    ``frames`` and each episode's return. A notebook shows it as the animation (``html``)."""
    path: Path | None
    frames: int
    returns: list[float]
    html: str = field(default="", repr=False)

    def _repr_html_(self) -> str | None:
        return self.html or None


def render(source: Run | Agent, path: str | Path | None = None, episodes: int = 1, seed: int = 0,
           max_steps: int = 500, fps: int = 15) -> Rendering:
    """Greedy episodes of ``source`` (a Run or an Agent), one after the other, as an animation: written
    to ``path`` (``.gif``, or ``.mp4`` where ffmpeg is installed), or without ``path`` returned as an
    HTML animation that a notebook shows. ``seed`` picks the evaluation episodes (the starts of
    ``zenrl render --seed``); an episode is cut at ``max_steps``."""
    for name, value in (("episodes", episodes), ("max_steps", max_steps), ("fps", fps)):
        if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
            raise ConfigError(f"{name} must be a whole number > 0, got {value!r}")
    writer = animation_writer(Path(path), fps, flag="path") if path is not None else None
    agent = source.agent() if isinstance(source, Run) else source
    if agent.cfg.env_id == "Acrobot-v1":
        frames, returns = acrobot_frames(agent, episodes, seed, max_steps)
        fig, draw = acrobot_drawing(agent, frames, episodes)
    else:
        frames, returns = rgb_frames(agent, episodes, seed, max_steps)
        fig, draw = image_drawing(agent, frames, episodes)
    movie = animation.FuncAnimation(fig, draw, frames=len(frames), interval=1000 / fps, blit=True)
    if path is None:
        fig.set_dpi(HTML_DPI)
        html = movie.to_jshtml(fps=fps, default_mode="once")
        return Rendering(None, len(frames), returns, html)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    movie.save(out, writer=writer, dpi=FILE_DPI)
    return Rendering(out, len(frames), returns)


def animation_writer(out: Path, fps: int, flag: str = "--out"):
    """The writer for ``out``'s format, refused before any work when it cannot be written here;
    ``flag`` is what the message calls the path."""
    suffix = Path(out).suffix.lower()
    check_run_dir(Path(os.path.abspath(out)).parent, flag=f"{flag}'s folder")  # the run directory's own check
    if suffix == ".gif":
        return animation.PillowWriter(fps=fps)
    if suffix == ".mp4":
        if not animation.writers.is_available("ffmpeg"):
            raise ValueError(f"{flag} {out}: an MP4 needs ffmpeg, which is not installed here (apt-get install "
                             "ffmpeg); a .gif needs nothing")
        return animation.FFMpegWriter(fps=fps)
    raise ValueError(f"{flag} {out}: give a .gif or an .mp4 file")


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
        env = gym.make(agent.cfg.env_id, render_mode="rgb_array", **agent.cfg.env_kwargs_dict)  # the run's env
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


def _figure(figsize: tuple[float, float]) -> Figure:
    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)  # a canvas of its own: no pyplot, no backend
    return fig


def acrobot_drawing(agent: Agent, frames: list[Frame], episodes: int):
    fig = _figure((4.5, 5.0))
    ax = fig.subplots()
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
    fig = _figure((width / 100, height / 100 + 0.4))
    ax = fig.subplots()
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


__all__ = ["Rendering", "render"]
