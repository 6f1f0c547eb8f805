"""Where a figure of ``zenrl.plots`` draws: a new figure that a notebook shows by itself, or the Axes a
caller gives (``ax=``: one Axes for a one-panel plot, a sequence or array of Axes of one figure for the
others). The figures are made without pyplot, so no backend is selected and no global figure state kept."""
from __future__ import annotations

import io
from typing import Callable

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure, FigureBase


class NotebookFigure(Figure):
    """A Figure that a notebook shows as a PNG by itself. A figure made without pyplot has no picture
    in a notebook until some code selects the inline backend (``%matplotlib inline``, or importing
    pyplot), and zenrl selects none."""

    def _repr_png_(self) -> bytes:
        buffer = io.BytesIO()
        self.savefig(buffer, format="png", bbox_inches="tight")
        return buffer.getvalue()


def new_grid(rows: int, cols: int, figsize: tuple[float, float]) -> tuple[Figure, np.ndarray]:
    """A new figure of ``rows`` x ``cols`` Axes, laid out by matplotlib's constrained layout."""
    fig = NotebookFigure(figsize=figsize, layout="constrained")
    return fig, fig.subplots(rows, cols, squeeze=False)


def grid_shape(panels: int, max_cols: int = 4) -> tuple[int, int]:
    """(rows, cols) with at most ``max_cols`` columns and as few empty slots as that allows."""
    rows = -(-panels // max_cols)
    return rows, -(-panels // rows)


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
