"""The maps of an agent over the two joint angles theta1 x theta2 in [-pi, pi]^2 at fixed angular
velocities: each one batched forward pass of the networks over the grid. They apply to an env whose
record (``zenrl.actors.envs.env_record``) says how its observation holds the two angles; the record
also names the actions and bounds the velocities."""
from __future__ import annotations

from typing import Callable

import matplotlib
import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from zenrl.actors.env_record import JointAngles
from zenrl.actors.envs import env_record
from zenrl.panels import grid_shape, new_grid, panel_axes
from zenrl.runs import Agent, Run


def has_angle_maps(env_id: str) -> bool:
    """Whether the maps over two joint angles apply: the env's record says how its observation holds them."""
    return env_record(env_id).angles is not None


def _agent(source: Run | Agent) -> Agent:
    agent = source.agent() if isinstance(source, Run) else source
    if not has_angle_maps(agent.cfg.env_id):
        raise ValueError(f"the maps are drawn over two joint angles, and the record of {agent.cfg.env_id} "
                         "(zenrl.actors.envs.env_record) says of none")
    return agent


def joint_angles(agent: Agent) -> JointAngles:
    """How the observation of the agent's env holds its two joint angles."""
    return env_record(agent.cfg.env_id).angles


def action_names(agent: Agent) -> tuple[str, ...]:
    return env_record(agent.cfg.env_id).names(agent.num_actions)


def velocity_bounds(agent: Agent) -> tuple[float, float]:
    """The largest |dtheta1|, |dtheta2| of the agent's env: the range of the velocity sliders."""
    return joint_angles(_agent(agent)).velocity_bounds


def angle_grid(joints: JointAngles, resolution: int, v1: float, v2: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """theta1 (rows) x theta2 (columns) in [-pi, pi]^2, and the (R*R, D) observations there of the env
    whose observation ``joints`` describes."""
    angles = np.linspace(-np.pi, np.pi, resolution)
    theta1, theta2 = np.meshgrid(angles, angles, indexing="ij")
    states = np.stack([theta1.ravel(), theta2.ravel(), np.full(theta1.size, float(v1)),
                       np.full(theta1.size, float(v2))], axis=1)
    return theta1, theta2, joints.observations(states)


def angle_maps(source: Run | Agent, v1: float = 0.0, v2: float = 0.0, resolution: int = 101) -> dict[str, np.ndarray]:
    """Everything the policy (and critic) define over the grid, as (R, R) or (R, R, A) arrays, with the
    grid's ``theta1`` and ``theta2``."""
    if not (np.isfinite(v1) and np.isfinite(v2)):
        raise ValueError(f"the maps' velocities must be finite numbers, got v1={v1}, v2={v2}")
    agent = _agent(source)
    theta1, theta2, obs = angle_grid(joint_angles(agent), resolution, v1, v2)
    described = agent.describe(obs)
    maps = {k: v.reshape(*theta1.shape, *v.shape[1:]) for k, v in described.items()}
    return {"theta1": theta1, "theta2": theta2, **maps}


def map_panels(maps: dict[str, np.ndarray], agent: Agent) -> list[tuple[str, np.ndarray, dict]]:
    """(title, (R, R) values, panel options) for each map of ``angle_maps(agent, ...)``. Panels of one quantity
    (every action's Q, every action's probability) share one colour scale, so they can be compared.

    DQN's three Q maps look alike: the state's value dominates them. Q(s, a) - max_b Q(s, b), the
    advantage of each action against the greedy one, is 0 where the action is greedy and shows by how
    much the others lose: that is what decides the greedy action."""
    names = action_names(agent)
    panels = []
    if "q" in maps:
        q = maps["q"]
        q_range = (float(q.min()), float(q.max()))
        advantage = q - q.max(axis=-1, keepdims=True)
        a_range = (min(float(advantage.min()), -1e-6), 0.0)
        panels += [(f"Q(s, {name})", q[..., a], {"label": "Q", "clim": q_range}) for a, name in enumerate(names)]
        panels += [(f"Q(s, {name}) - max_b Q(s, b)", advantage[..., a], {"label": "advantage", "cmap": "Blues_r",
                                                                          "clim": a_range})
                   for a, name in enumerate(names)]
    if "probs" in maps:
        probs = maps["probs"]
        panels += [(f"pi({name} | s)", probs[..., a], {"label": "probability", "cmap": "magma", "clim": (0.0, 1.0)})
                   for a, name in enumerate(names)]
        entropy = -(probs * np.log(np.clip(probs, 1e-12, 1.0))).sum(axis=-1)
        panels.append(("entropy of pi(. | s)", entropy, {"label": "nats", "cmap": "cividis",
                                                          "clim": (0.0, float(np.log(probs.shape[-1])))}))
    if "value" in maps:
        panels.append(("max_a Q(s, a)" if "q" in maps else "V(s)", maps["value"], {"label": "value"}))
    if "return_std" in maps:  # QR-DQN's: how widely the greedy action's return may fall
        panels.append(("std of the greedy action's return", maps["return_std"],
                       {"label": "std of the discounted return", "cmap": "plasma",
                        "clim": (0.0, max(float(maps["return_std"].max()), 1e-6))}))
    panels.append(("greedy action", maps["greedy"], {"actions": names}))
    labels = joint_angles(agent).axis_labels
    return [(title, values, {"axis_labels": labels, **options}) for title, values, options in panels]


def draw_map(ax: Axes, values: np.ndarray, title: str, cmap: str = "viridis", label: str = "",
             actions: tuple[str, ...] | None = None, clim: tuple[float, float] | None = None, colorbar: bool = True,
             axis_labels: tuple[str, str] = ("theta1 (rad)", "theta2 (rad)")):
    """One map panel, with its colour bar unless ``colorbar`` is False; returns the image, whose data
    a redraw replaces. ``actions``: the names of the actions that ``values`` are, one colour each."""
    extent = (-np.pi, np.pi, -np.pi, np.pi)
    if actions is not None:
        image = ax.imshow(values.T, origin="lower", extent=extent, aspect="auto", vmin=-0.5,
                          vmax=len(actions) - 0.5, cmap=matplotlib.colormaps["coolwarm"].resampled(len(actions)))
        if colorbar:
            action_colorbar(image, ax, actions)
    else:
        image = ax.imshow(values.T, origin="lower", extent=extent, cmap=cmap, aspect="auto")
        if clim is not None:
            image.set_clim(*clim)
        if colorbar:
            ax.figure.colorbar(image, ax=ax, label=label)
    ax.set_title(title)
    ax.set_xlabel(axis_labels[0])
    ax.set_ylabel(axis_labels[1])
    return image


def action_colorbar(image, ax, actions: tuple[str, ...], **options):
    """The colour bar of greedy-action maps (one Axes, or a list that shares it): one colour per action,
    named."""
    owner = (ax[0] if isinstance(ax, list) else ax).figure
    bar = owner.colorbar(image, ax=ax, ticks=range(len(actions)), **options)
    bar.ax.set_yticklabels(actions)
    return bar


def draw_maps(axes: list[Axes], panels: list[tuple[str, np.ndarray, dict]]) -> list:
    """Each panel of ``map_panels`` in its Axes; returns the images, for ``update_maps``."""
    return [draw_map(ax, values, title, **options) for ax, (title, values, options) in zip(axes, panels)]


def update_maps(images: list, panels: list[tuple[str, np.ndarray, dict]]) -> None:
    """Put new panels' values (the same algorithm's, at other velocities) into the images ``draw_maps``
    returned, without drawing anything anew; a panel without fixed limits rescales to its values."""
    for image, (_, values, options) in zip(images, panels):
        image.set_data(values.T)
        if "actions" not in options:
            image.set_clim(*options.get("clim", (float(values.min()), float(values.max()))))


def map_note(agent: Agent) -> str:
    """What a map's numbers are, said on the figure: a value is a discounted return, far smaller in size
    than an episode's return, and what the angles' zeros are (the env's record says)."""
    gamma = agent.config.get("gamma")
    discounted = f"values are discounted returns (gamma {gamma:g}), not episode returns" if gamma else ""
    return "; ".join(part for part in (discounted, joint_angles(agent).note) if part)


def maps_title(agent: Agent, v1: float, v2: float) -> str:
    return f"{agent.title}\nangular velocities dtheta1 = {v1:g}, dtheta2 = {v2:g} rad/s\n{map_note(agent)}"


def maps(source: Run | Agent, v1: float = 0.0, v2: float = 0.0, resolution: int = 101, ax=None) -> Figure:
    """Q of each action and max_a Q (DQN, QR-DQN), or each action's probability and V (policy gradient), and the
    greedy action, over theta1 x theta2 at the angular velocities ``v1``, ``v2`` (rad/s).

    DQN has 8 panels; QR-DQN 9, DQN's with Q as the quantiles' mean and the standard deviation of the
    greedy action's return distribution; REINFORCE 5, or 6 with ``--baseline value``; the actor-critic
    and PPO 6.
    ``ax``: a sequence or array of at least that many Axes of one figure to draw into (row-major),
    whose title is then left to the caller."""
    agent = _agent(source)
    panels = map_panels(angle_maps(agent, v1, v2, resolution), agent)
    rows, cols = grid_shape(len(panels))
    fig, axes = panel_axes(ax, len(panels), f"maps of a {agent.algo} agent", lambda: new_grid(
        rows, cols, (4.6 * cols, 3.8 * rows)))
    draw_maps(axes, panels)
    if ax is None:
        fig.suptitle(maps_title(agent, v1, v2))
    return fig


def live_maps(source: Run | Agent, v1: float = 0.0, v2: float = 0.0, resolution: int = 61, scale: float = 1.0,
              dpi: float = 72) -> tuple[Figure, Callable[[float, float], None]]:
    """The ``maps`` figure at ``scale`` times its size, rendered on an Agg canvas, and a function
    ``redraw(v1, v2)`` that renders the maps at other velocities into the same canvas, whose
    ``buffer_rgba()`` then holds the picture.

    The figure is laid out and drawn once. A redraw puts the new arrays and colour limits into the
    images and renders only what changes (the images, the colour bars, the title) over a saved copy of
    everything else: the axes, their ticks and labels took most of a full draw."""
    agent = _agent(source)
    panels = map_panels(angle_maps(agent, v1, v2, resolution), agent)
    rows, cols = grid_shape(len(panels))
    fig, axes = new_grid(rows, cols, (4.6 * cols * scale, 3.8 * rows * scale))
    fig.set_dpi(dpi)
    canvas = FigureCanvasAgg(fig)
    axes = list(axes.ravel())
    for extra in axes[len(panels):]:
        extra.axis("off")
    images = draw_maps(axes, panels)
    title = fig.suptitle(maps_title(agent, v1, v2))
    canvas.draw()  # lays the figure out
    fig.set_layout_engine("none")  # and keeps that layout from now on
    bars = [image.colorbar.ax for image in images if image.colorbar is not None]
    changing = [*images, *bars, title]
    for artist in changing:
        artist.set_visible(False)
    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)  # everything that stays as it is
    for artist in changing:
        artist.set_visible(True)

    def redraw(v1: float, v2: float) -> None:
        update_maps(images, map_panels(angle_maps(agent, v1, v2, resolution), agent))
        title.set_text(maps_title(agent, v1, v2))
        canvas.restore_region(background)
        for image in images:
            image.axes.draw_artist(image)
            for spine in image.axes.spines.values():  # the frame, which the image would cover
                image.axes.draw_artist(spine)
        for bar in bars:
            fig.draw_artist(bar)
        fig.draw_artist(title)
    redraw(v1, v2)
    return fig, redraw


def velocity_grid(source: Run | Agent, v1s=(-4.0, 0.0, 4.0), v2s=(-8.0, 0.0, 8.0), resolution: int = 61,
                  ax=None) -> Figure:
    """The value and the greedy action at each (dtheta1, dtheta2) pair: the headless explorer. The value
    panels share one colour scale, and one colour bar.

    One row per ``v1s`` value, and two panels (value, greedy action) per ``v2s`` value in it:
    ``ax``, at least len(v1s) * 2 * len(v2s) Axes of one figure in that row-major order."""
    agent = _agent(source)
    v1s, v2s = tuple(v1s), tuple(v2s)
    if not v1s or not v2s:
        raise ValueError("velocity_grid needs at least one value in v1s and in v2s")
    rows, cols = len(v1s), 2 * len(v2s)
    fig, axes = panel_axes(ax, rows * cols, "velocity_grid", lambda: new_grid(
        rows, cols, (1.95 * cols + 1.5, 1.85 * rows + 1.0)))
    names = action_names(agent)
    grid = {(v1, v2): angle_maps(agent, v1, v2, resolution) for v1 in v1s for v2 in v2s}
    has_value = "value" in next(iter(grid.values()))
    label = "V" if has_value and "q" not in next(iter(grid.values())) else "max_a Q" if has_value else "max_a pi(a|s)"
    values = {key: m["value"] if has_value else m["probs"].max(axis=-1) for key, m in grid.items()}
    clim = (min(float(v.min()) for v in values.values()), max(float(v.max()) for v in values.values()))
    value_images, greedy_images = [], []
    for i, v1 in enumerate(v1s):
        for j, v2 in enumerate(v2s):
            for k, (kind, data) in enumerate(((label, values[v1, v2]), ("greedy", grid[v1, v2]["greedy"]))):
                panel = axes[i * cols + 2 * j + k]
                image = draw_map(panel, data, f"{kind}, v = ({v1:g}, {v2:g})", clim=clim,
                                 actions=names if kind == "greedy" else None,
                                 colorbar=False, axis_labels=("theta1 (rad)" if i == rows - 1 else "",
                                                              "theta2 (rad)" if 2 * j + k == 0 else ""))
                panel.title.set_fontsize(9)
                (greedy_images if kind == "greedy" else value_images).append((panel, image))
    # Both colour bars at the right of the whole grid: beside the value panels alone, one would sit
    # between two columns
    axes[0].figure.colorbar(value_images[0][1], ax=axes, label=label, shrink=0.8, pad=0.01)
    action_colorbar(greedy_images[0][1], axes, names, shrink=0.8, pad=0.01)
    if ax is None:
        fig.suptitle(f"{agent.title}: maps at a grid of angular velocities v = (dtheta1, dtheta2) rad/s\n"
                     f"{map_note(agent)}", fontsize=10)
    return fig
