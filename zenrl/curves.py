"""The curves of a run: the learning curve (every episode's return, its rolling mean, the greedy
evaluations and the solve line, against env steps or wall time; several runs overlaid) and whatever
the algorithm logs per update."""
from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from zenrl.actors.envs import env_info
from zenrl.algos import ALGORITHMS
from zenrl.panels import NotebookFigure, new_grid, one_axes, panel_axes, root_figure
from zenrl.runs import Run

# metrics.csv's columns that are not learning curves, beside an algorithm's own count_metrics
COUNTERS = {"kind", "wall_s", "env_steps", "updates", "weights_version", "episode_return", "episode_length",
            "eval_mean", "eval_std"}
X_AXES = {"env_steps": "env steps", "wall_s": "wall time (s)"}  # what a learning curve can be drawn against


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
                           lambda: new_grid(rows, cols, (5 * cols, 3.2 * rows)))
    for panel, column in zip(axes, columns):
        panel.plot(updates["env_steps"], updates[column], lw=0.8)
        panel.set_title(column)
        panel.set_xlabel("env steps")
        panel.set_ylabel(column)
        panel.grid(alpha=0.3)
    if ax is None:
        fig.suptitle(f"Training curves: {run.title}")
    return fig
