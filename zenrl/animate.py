"""``zenrl.render``: greedy episodes of an agent as an animation, into a GIF or MP4 file or, in a
notebook, as an HTML animation with play controls.

    zenrl.render(agent, "episode.gif")     # a file (.mp4 needs ffmpeg); returns a Rendering
    zenrl.render(agent)                    # a notebook shows the returned Rendering as an animation

An env whose record (``zenrl.actors.envs.env_record``) has a drawing (Acrobot's) is drawn from its
state, any other env from Gymnasium's own ``rgb_array`` rendering; each frame says the action taken
(as the record names it) and the return so far. The figures are made without
pyplot, so no matplotlib backend is selected.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from matplotlib import animation
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from zenrl.actors.env_record import Drawing
from zenrl.actors.envs import EVAL_SEED_OFFSET, env_record
from zenrl.algos import ConfigError
from zenrl.launch.rundir import check_run_dir
from zenrl.runs import Agent, Run

FILE_DPI = 80
HTML_DPI = 72  # every frame is embedded in the notebook: a smaller one keeps the notebook small


class Frame(NamedTuple):
    episode: int
    step: int
    total: float  # the return so far
    action: int | None  # the action taken from here (None at an episode's last frame)
    picture: object  # the pose of the record's drawing (Acrobot's theta1, theta2), else an RGB array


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
    frames, returns = episode_frames(agent, episodes, seed, max_steps)
    record = env_record(agent.cfg.env_id)
    names = record.names(agent.num_actions)
    if record.drawing is not None:
        fig, draw = state_drawing(agent, record.drawing, frames, episodes, names)
    else:
        fig, draw = image_drawing(agent, frames, episodes, names)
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


def episode_env(agent: Agent):
    """A vector env of one env of the agent's, to play episodes on (next-step autoreset: after an episode's
    last step the env still holds its end), and what a frame keeps of it: the pose of the record's drawing,
    else Gymnasium's ``rgb_array`` picture of the env made as the run made it."""
    record = env_record(agent.cfg.env_id)
    if record.drawing is not None:
        return record.make_vector_env(1, AutoresetMode.NEXT_STEP), record.drawing.pose
    try:
        env = gym.make_vec(agent.cfg.env_id, num_envs=1, vectorization_mode="sync", render_mode="rgb_array",
                           vector_kwargs={"autoreset_mode": AutoresetMode.NEXT_STEP}, **agent.cfg.env_kwargs_dict)
    except gym.error.DependencyNotInstalled as exc:
        raise ValueError(f"zenrl render: {agent.cfg.env_id} draws itself with a package that is not installed "
                         f"({' '.join(str(exc).split())}); pip install 'zenrl[render]'") from None
    return env, lambda env: env.render()[0]


def episode_frames(agent: Agent, episodes: int, seed: int, max_steps: int) -> tuple[list[Frame], list[float]]:
    """Every frame of ``episodes`` greedy episodes from evaluation seeds picked by ``seed``, each cut at
    ``max_steps``, and each episode's return."""
    env, picture = episode_env(agent)
    frames, returns = [], []
    for episode in range(episodes):
        obs, _ = env.reset(seed=EVAL_SEED_OFFSET + seed * 1000 + episode)
        total, step, done = 0.0, 0, False
        while not done:
            action = agent.predict(obs[0])
            frames.append(Frame(episode, step, total, action, picture(env)))
            obs, reward, terminated, truncated, _ = env.step(np.array([action]))
            total, step = total + float(reward[0]), step + 1
            done = bool(terminated[0] or truncated[0]) or step >= max_steps
        frames.append(Frame(episode, step, total, None, picture(env)))  # the end: autoreset is on the next step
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


def state_drawing(agent: Agent, drawing: Drawing, frames: list[Frame], episodes: int, names):
    fig = _figure(drawing.figsize)
    ax = fig.subplots()
    frame_drawn = drawing.setup(ax)
    ax.set_title(f"{agent.algo}, greedy policy ({agent.env_steps:,} env steps)", fontsize=9)

    def draw(i):
        frame = frames[i]
        return frame_drawn(frame.picture, frame.action, caption(frame, episodes, names))
    return fig, draw


def image_drawing(agent: Agent, frames: list[Frame], episodes: int, names):
    first = frames[0].picture
    height, width = first.shape[:2]
    fig = _figure((width / 100, height / 100 + 0.4))
    ax = fig.subplots()
    image = ax.imshow(first)
    ax.set_axis_off()
    ax.set_title(f"{agent.algo} on {agent.cfg.env_id}, greedy policy", fontsize=9)
    label = ax.text(8, 8, "", fontsize=8, va="top", family="monospace", color="black",
                    bbox={"facecolor": "white", "alpha": 0.7, "edgecolor": "none"})

    def draw(i):
        image.set_data(frames[i].picture)
        label.set_text(caption(frames[i], episodes, names))
        return image, label
    return fig, draw


__all__ = ["Rendering", "render"]
