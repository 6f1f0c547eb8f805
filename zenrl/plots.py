"""Every figure of a run, as a function that returns a ``matplotlib.figure.Figure``.

    run = zenrl.Run("runs/ppo-seed0-...")
    zenrl.plots.learning_curve(run)              # returns over env steps and wall time
    zenrl.plots.learning_curve([run1, run2], labels=["gamma 0.99", "gamma 0.9"])   # overlaid
    zenrl.plots.maps(run.agent(), v1=0, v2=0)    # Q / pi / V / greedy action over the two joint angles
    fig.savefig("maps.png")                      # or let a notebook show it

Every function takes ``ax=`` to draw into Axes of the caller's figure instead of a new one: one
``Axes`` for a one-panel plot (``learning_curve``), a sequence or array of Axes of one figure, at
least as many as the plot has panels, for the others (extra Axes are switched off). It returns the
figure either way.

The figures are made without pyplot, so this module never selects a backend and keeps no global
figure state: a notebook shows a returned figure inline, and ``zenrl plot`` saves each one. Every
map is one batched forward pass of the networks over a theta1 x theta2 grid in [-pi, pi]^2 at fixed
angular velocities; ``angle_maps`` returns the arrays themselves.
"""
from __future__ import annotations

import io
from pathlib import Path
from typing import Callable

import matplotlib
import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.figure import Figure, FigureBase

from zenrl.actors.envs import env_info
from zenrl.algos import ALGORITHMS
from zenrl.api import Agent, Run

ACTION_NAMES = ("torque -1", "torque 0", "torque +1")  # Acrobot-v1's three actions
ACROBOT_VELOCITY_BOUNDS = (4 * np.pi, 9 * np.pi)  # Acrobot-v1's |dtheta1|, |dtheta2| limits
MAX_PAIR_DIMS = 8  # a pair plot of more observation dimensions has panels too small to read
# metrics.csv's columns that are not learning curves, beside an algorithm's own count_metrics
COUNTERS = {"kind", "wall_s", "env_steps", "updates", "weights_version", "episode_return", "episode_length",
            "eval_mean", "eval_std"}
X_AXES = {"env_steps": "env steps", "wall_s": "wall time (s)"}  # what a learning curve can be drawn against


class NotebookFigure(Figure):
    """A Figure that a notebook shows as a PNG by itself. A figure made without pyplot has no picture
    in a notebook until some code selects the inline backend (``%matplotlib inline``, or importing
    pyplot), and this module selects none."""

    def _repr_png_(self) -> bytes:
        buffer = io.BytesIO()
        self.savefig(buffer, format="png", bbox_inches="tight")
        return buffer.getvalue()


def has_angle_maps(env_id: str) -> bool:
    """Whether the maps over the two joint angles apply: Acrobot's observation is cos, sin of both angles
    and both angular velocities."""
    return "Acrobot" in env_id and env_info(env_id).obs_dim == 6


def _agent(source: Run | Agent) -> Agent:
    agent = source.agent() if isinstance(source, Run) else source
    if not has_angle_maps(agent.cfg.env_id):
        raise ValueError(f"the maps are drawn over Acrobot's two joint angles; this run is on {agent.cfg.env_id}")
    return agent


# --- where a figure draws: a new figure, or the caller's Axes ----------------------------------

def root_figure(ax: Axes) -> Figure:
    """The Figure that ``ax`` is in, also when it sits in a SubFigure."""
    figure = ax.figure
    while not isinstance(figure, Figure) and isinstance(getattr(figure, "figure", None), FigureBase) \
            and figure.figure is not figure:
        figure = figure.figure
    return figure


def one_axes(ax, what: str) -> Axes:
    """The caller's one Axes for a one-panel plot, refused with what to give instead."""
    if not isinstance(ax, Axes):
        raise TypeError(f"{what} draws one panel: give ax= one matplotlib Axes (e.g. fig.subplots()), "
                        f"got {type(ax).__name__}")
    return ax


def panel_axes(ax, panels: int, what: str, new: Callable[[], tuple[Figure, np.ndarray]]) -> tuple[Figure, list]:
    """The Figure and the flat list of Axes a plot of ``panels`` panels draws into: a new figure's
    (``new()``) or the caller's ``ax``, a sequence or array of at least ``panels`` Axes of one figure,
    taken in row-major order; the Axes beyond the panels are switched off."""
    if ax is None:
        fig, axes = new()
        axes = list(np.asarray(axes, dtype=object).ravel())
    else:
        axes = [ax] if isinstance(ax, Axes) else list(np.asarray(ax, dtype=object).ravel())
        if not all(isinstance(a, Axes) for a in axes):
            raise TypeError(f"{what}: ax= must be matplotlib Axes (e.g. fig.subplots(rows, cols)), got "
                            f"{', '.join(sorted({type(a).__name__ for a in axes if not isinstance(a, Axes)}))}")
        if len(axes) < panels:
            raise ValueError(f"{what} draws {panels} panel{'s' * (panels != 1)}; ax= gives {len(axes)} Axes: give "
                             f"at least {panels} (e.g. fig.subplots{grid_shape(max(panels, 1))})")
        figures = {id(root_figure(a)) for a in axes}
        if len(figures) > 1:
            raise ValueError(f"{what}: the Axes of ax= must all be in one figure")
        fig = root_figure(axes[0])
    for extra in axes[panels:]:
        extra.axis("off")
    return fig, axes[:panels]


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
    if "return_std" in maps:  # QR-DQN's: how widely the greedy action's return may fall
        panels.append(("std of the greedy action's return", maps["return_std"],
                       {"label": "std of the discounted return", "cmap": "plasma",
                        "clim": (0.0, max(float(maps["return_std"].max()), 1e-6))}))
    panels.append(("greedy action", maps["greedy"], {"discrete": True}))
    return panels


def grid_shape(panels: int, max_cols: int = 4) -> tuple[int, int]:
    """(rows, cols) with at most ``max_cols`` columns and as few empty slots as that allows."""
    rows = -(-panels // max_cols)
    return rows, -(-panels // rows)


def draw_map(ax: Axes, values: np.ndarray, title: str, cmap: str = "viridis", label: str = "",
             discrete: bool = False, clim: tuple[float, float] | None = None, colorbar: bool = True,
             axis_labels: tuple[str, str] = ("theta1 (rad), 0: link 1 hangs down", "theta2 (rad), to link 1")):
    """One map panel, with its colour bar unless ``colorbar`` is False; returns the image, whose data
    a redraw replaces."""
    extent = (-np.pi, np.pi, -np.pi, np.pi)
    if discrete:
        image = ax.imshow(values.T, origin="lower", extent=extent, aspect="auto", vmin=-0.5,
                          vmax=len(ACTION_NAMES) - 0.5,
                          cmap=matplotlib.colormaps["coolwarm"].resampled(len(ACTION_NAMES)))
        if colorbar:
            action_colorbar(image, ax)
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


def action_colorbar(image, ax, **options):
    """The colour bar of greedy-action maps (one Axes, or a list that shares it): one colour per action,
    named."""
    owner = (ax[0] if isinstance(ax, list) else ax).figure
    bar = owner.colorbar(image, ax=ax, ticks=range(len(ACTION_NAMES)), **options)
    bar.ax.set_yticklabels(ACTION_NAMES)
    return bar


def draw_maps(axes: list[Axes], panels: list[tuple[str, np.ndarray, dict]]) -> list:
    """Each panel of ``map_panels`` in its Axes; returns the images, for ``update_maps``."""
    return [draw_map(ax, values, title, **options) for ax, (title, values, options) in zip(axes, panels)]


def update_maps(images: list, panels: list[tuple[str, np.ndarray, dict]]) -> None:
    """Put new panels' values (the same algorithm's, at other velocities) into the images ``draw_maps``
    returned, without drawing anything anew; a panel without fixed limits rescales to its values."""
    for image, (_, values, options) in zip(images, panels):
        image.set_data(values.T)
        if not options.get("discrete"):
            image.set_clim(*options.get("clim", (float(values.min()), float(values.max()))))


def map_note(agent: Agent) -> str:
    """What a map's numbers are, said on the figure: a value is a discounted return, far smaller in size
    than an episode's return, and the angles are those of Acrobot's observation."""
    gamma = agent.config.get("gamma")
    discounted = f"values are discounted returns (gamma {gamma:g}), not episode returns; " if gamma else ""
    return (f"{discounted}theta1 = 0: the first link hangs straight down; theta2 = 0: the second link "
            "continues the first")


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
    panels = map_panels(angle_maps(agent, v1, v2, resolution))
    rows, cols = grid_shape(len(panels))
    fig, axes = panel_axes(ax, len(panels), f"maps of a {agent.algo} agent", lambda: _new_grid(
        rows, cols, (4.6 * cols, 3.8 * rows)))
    draw_maps(axes, panels)
    if ax is None:
        fig.suptitle(maps_title(agent, v1, v2))
    return fig


def _new_grid(rows: int, cols: int, figsize: tuple[float, float]) -> tuple[Figure, np.ndarray]:
    fig = NotebookFigure(figsize=figsize, layout="constrained")
    return fig, fig.subplots(rows, cols, squeeze=False)


def live_maps(source: Run | Agent, v1: float = 0.0, v2: float = 0.0, resolution: int = 61, scale: float = 1.0,
              dpi: float = 72) -> tuple[Figure, Callable[[float, float], None]]:
    """The ``maps`` figure at ``scale`` times its size, rendered on an Agg canvas, and a function
    ``redraw(v1, v2)`` that renders the maps at other velocities into the same canvas, whose
    ``buffer_rgba()`` then holds the picture.

    The figure is laid out and drawn once. A redraw puts the new arrays and colour limits into the
    images and renders only what changes (the images, the colour bars, the title) over a saved copy of
    everything else: the axes, their ticks and labels took most of a full draw."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    agent = _agent(source)
    panels = map_panels(angle_maps(agent, v1, v2, resolution))
    rows, cols = grid_shape(len(panels))
    fig, axes = _new_grid(rows, cols, (4.6 * cols * scale, 3.8 * rows * scale))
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
        update_maps(images, map_panels(angle_maps(agent, v1, v2, resolution)))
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
    fig, axes = panel_axes(ax, rows * cols, "velocity_grid", lambda: _new_grid(
        rows, cols, (1.95 * cols + 1.5, 1.85 * rows + 1.0)))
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
                image = draw_map(panel, data, f"{kind}, v = ({v1:g}, {v2:g})", clim=clim, discrete=kind == "greedy",
                                 colorbar=False, axis_labels=("theta1 (rad)" if i == rows - 1 else "",
                                                              "theta2 (rad)" if 2 * j + k == 0 else ""))
                panel.title.set_fontsize(9)
                (greedy_images if kind == "greedy" else value_images).append((panel, image))
    # Both colour bars at the right of the whole grid: beside the value panels alone, one would sit
    # between two columns
    axes[0].figure.colorbar(value_images[0][1], ax=axes, label=label, shrink=0.8, pad=0.01)
    action_colorbar(greedy_images[0][1], axes, shrink=0.8, pad=0.01)
    if ax is None:
        fig.suptitle(f"{agent.title}: maps at a grid of angular velocities v = (dtheta1, dtheta2) rad/s\n"
                     f"{map_note(agent)}", fontsize=10)
    return fig


# --- curves --------------------------------------------------------------------------

def _rows(metrics: pd.DataFrame, kind: str) -> pd.DataFrame:
    return metrics[metrics["kind"] == kind] if len(metrics) else metrics


def _runs(runs) -> list[Run]:
    """One run or several, each a ``Run`` or a run directory."""
    many = [runs] if isinstance(runs, (Run, str, Path)) else list(runs)
    if not many:
        raise ValueError("learning_curve needs at least one run")
    return [run if isinstance(run, Run) else Run(run) for run in many]


def learning_curve(runs, window: int = 100, ax=None, x: str | None = None, labels=None) -> Figure:
    """Every episode's return (faint) and its rolling mean over ``window`` episodes (bold), the greedy
    evaluations of --eval-every, and the solve line, against env steps and against wall seconds.

    ``runs``: one ``Run`` (or run directory) or a list of them, overlaid; ``labels``, one per run, name
    them in the legend (default: each run's title), and runs with the same label share a colour, so the
    seeds of one setting read as one group. With several runs only the rolling means and evaluations
    are drawn. ``x``: ``"env_steps"`` or ``"wall_s"``, one panel against it (default: both panels).
    ``ax``: one Axes to draw one panel into, against ``x`` (default ``"env_steps"``)."""
    if window < 1:
        raise ValueError(f"window must be >= 1 episode, got {window}")
    if x is not None and x not in X_AXES:
        raise ValueError(f"x must be one of {', '.join(map(repr, X_AXES))}, got {x!r}")
    runs = _runs(runs)
    labels = [run.title for run in runs] if labels is None else [str(label) for label in labels]
    if len(labels) != len(runs):
        raise ValueError(f"labels: {len(labels)} given for {len(runs)} run(s); give one per run")
    xs = [x] if x is not None or ax is not None else list(X_AXES)
    xs = [x or "env_steps" for x in xs]
    if ax is None:
        fig = NotebookFigure(figsize=(13, 4.5) if len(xs) == 2 else (7.5, 4.5), layout="constrained")
        axes = list(fig.subplots(1, len(xs), squeeze=False)[0])
    else:
        axes = [one_axes(ax, "learning_curve with ax=")]
        fig = root_figure(ax)
    single = len(runs) == 1
    palette = matplotlib.colormaps["tab10"].colors
    colours = {label: palette[i % len(palette)] for i, label in enumerate(dict.fromkeys(labels))}
    data = [(run.metrics, label) for run, label in zip(runs, labels)]
    thresholds = {env_info(run.config["env_id"]).reward_threshold for run in runs} - {None}
    for panel, column in zip(axes, xs):
        labelled: set[str] = set()
        for metrics, label in data:
            episodes, evaluations = _rows(metrics, "episode"), _rows(metrics, "eval")
            colour = "tab:blue" if single else colours[label]
            first = label not in labelled and len(episodes) > 0
            if len(episodes):
                labelled.add(label)
                if single:
                    panel.plot(episodes[column], episodes["episode_return"], color=colour, alpha=0.15, lw=0.6,
                               label="episode return")
                # Drawn bold only once its window is full: the mean of the first few episodes swings widely
                rolling = episodes["episode_return"].rolling(window, min_periods=1).mean().to_numpy()
                steps, index = episodes[column].to_numpy(), np.arange(len(rolling))
                full = index >= window - 1
                # Several runs: a label's one legend entry goes on a line that has points
                named = label if first and not single else None
                panel.plot(steps[index < window], rolling[index < window], color=colour, lw=1.2, ls="--",
                           alpha=0.6, label=f"rolling mean, fewer than {window} episodes yet" if single else
                           named if not full.any() else None)
                panel.plot(steps[full], rolling[full], color=colour, lw=2.2 if single else 1.6,
                           label=f"rolling mean ({window} episodes)" if single else named if full.any() else None)
            if len(evaluations):
                panel.errorbar(evaluations[column], evaluations["eval_mean"], yerr=evaluations["eval_std"],
                               color="tab:orange" if single else colour, marker="o", ms=4, lw=1.5 if single else 0.8,
                               capsize=2, ls="-" if single else ":",
                               label="greedy evaluation (mean, std)" if single else None)
        for threshold in sorted(thresholds):
            panel.axhline(threshold, color="tab:red", ls="--", lw=1.2, label=f"solved ({threshold:g})")
        panel.set_xlabel(X_AXES[column])
        panel.set_ylabel("return (undiscounted)")
        panel.grid(alpha=0.3)
        if single and not len(_rows(data[0][0], "episode")):
            panel.text(0.5, 0.5, "no finished episode yet", transform=panel.transAxes, ha="center", color="gray")
    axes[0].legend(loc="best", fontsize=8)
    if ax is None:
        fig.suptitle(f"Learning curve: {runs[0].title}" if single else
                     f"Learning curves of {len(runs)} runs, rolling mean of {window} episodes")
    return fig


def training_columns(metrics: pd.DataFrame, algo: str) -> list[str]:
    updates = _rows(metrics, "update")
    skip = COUNTERS | set(ALGORITHMS[algo].count_metrics if algo in ALGORITHMS else ())  # a run of an unregistered one
    return [c for c in metrics.columns if c not in skip and len(updates) and updates[c].notna().any()]


def training_curves(run: Run, ax=None) -> Figure:
    """Whatever the algorithm logs per update (loss terms, entropy, approximate KL, clip fraction, mean Q,
    epsilon, policy lag) against env steps, one panel each (``training_columns`` names them); ``ax``, at
    least that many Axes of one figure."""
    metrics = run.metrics
    updates, columns = _rows(metrics, "update"), training_columns(metrics, run.config["algo"])
    cols = min(3, max(1, len(columns)))
    rows = max(1, -(-len(columns) // cols))
    fig, axes = panel_axes(ax, len(columns), f"training_curves of this {run.config['algo']} run",
                           lambda: _new_grid(rows, cols, (5 * cols, 3.2 * rows)))
    for panel, column in zip(axes, columns):
        panel.plot(updates["env_steps"], updates[column], lw=0.8)
        panel.set_title(column)
        panel.set_xlabel("env steps")
        panel.set_ylabel(column)
        panel.grid(alpha=0.3)
    if ax is None:
        fig.suptitle(f"Training curves: {run.title}")
    return fig


# --- visited states --------------------------------------------------------------------

def acrobot_states(observations: np.ndarray) -> np.ndarray:
    """(n, 4) theta1, theta2, dtheta1, dtheta2 from Acrobot observations."""
    return np.stack([np.arctan2(observations[:, 1], observations[:, 0]),
                     np.arctan2(observations[:, 3], observations[:, 2]), observations[:, 4], observations[:, 5]], 1)


def visited_states(run: Run, v1: float = 0.0, v2: float = 0.0, max_points: int = 5000, ax=None) -> Figure:
    """A pair plot over a uniform sample of every state the actors visited. For Acrobot its axes are
    theta1, theta2 and both angular velocities, with the maps' velocity slice (``v1``, ``v2``: give the
    maps' own) in red: where a map lies outside the cloud, the network is extrapolating. For any other
    env they are the observation's own dimensions. ``ax``: at least D x D Axes of one figure (D = 4 for
    Acrobot), row-major."""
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
    fig, flat = panel_axes(ax, dims * dims, "visited_states", lambda: _new_grid(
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
                                                               f"dtheta2 = {v2:g})" if acrobot else ""))
    return fig


__all__ = ["angle_maps", "has_angle_maps", "learning_curve", "maps", "training_curves", "velocity_grid",
           "visited_states"]
