"""zenrl in a Jupyter notebook: ``zenrl.explore`` (the maps of an agent under two velocity sliders),
and the progress bar ``zenrl.train`` shows there instead of progress lines.

Both need the optional extra ``pip install 'zenrl[notebook]'`` (ipywidgets; tqdm for the bar). The
terminal's window with sliders is ``zenrl explore RUN_DIR``.

The maps are drawn once; a slider's move puts the new arrays into the same figure and renders it
into an ``ipywidgets.Image``. Nothing is displayed or cleared from a callback: the cell's one output
is the widget itself, which a notebook executed headless (nbclient, nbconvert) records and moves past.
"""
from __future__ import annotations

import base64
import io
import sys
from contextlib import contextmanager

from zenrl.actors.envs import environment_variable
from zenrl.algos import TrainConfig, get_algorithm
from zenrl.launch.sinks import MetricsRecord, Sink
from zenrl.learner.progress import BAR_ENV
from zenrl.runs import Agent, Run

DPI = 72  # of the picture a slider's move renders: a smaller one renders sooner
SCALE = 0.8  # of the size of zenrl.plots.maps, so the figure fits a notebook's width


def explore(source: Run | Agent, resolution: int = 61, step: float = 0.25):
    """Sliders for dtheta1 and dtheta2 over the env's velocity range (its record's) that redraw the maps of
    ``zenrl.plots.maps`` in place as they move. Returns the widget (a notebook shows it as the cell's
    value; where no widget can show, as in a notebook rendered to HTML without its widget state, it
    shows the maps as a PNG). Its ``figure`` is the figure drawn, and ``redraw(v1, v2)`` what a slider's
    move does."""
    try:
        import ipywidgets as widgets
    except ImportError:
        raise ImportError("zenrl.explore needs ipywidgets: pip install 'zenrl[notebook]' "
                          "(in a terminal, zenrl explore RUN_DIR opens a window instead)") from None
    from zenrl import plots  # matplotlib, only for the sliders: zenrl.train imports this module too

    class Explorer(widgets.VBox):
        def _repr_mimebundle_(self, **kwargs):
            bundle = super()._repr_mimebundle_(**kwargs)
            return {**bundle, "image/png": base64.b64encode(self.image.value).decode("ascii")}

    agent = source.agent() if isinstance(source, Run) else source
    figure, update = plots.live_maps(agent, 0.0, 0.0, resolution, scale=SCALE, dpi=DPI)
    max_v1, max_v2 = plots.velocity_bounds(agent)
    sliders = [widgets.FloatSlider(value=0.0, min=-bound, max=bound, step=step, description=name,
                                   continuous_update=False)
               for name, bound in (("dtheta1", max_v1), ("dtheta2", max_v2))]
    image = widgets.Image(value=_png(figure), format="png", layout=widgets.Layout(max_width="100%", height="auto"))
    box = Explorer([widgets.HBox(sliders), image])
    box.figure, box.image = figure, image

    def redraw(v1: float, v2: float) -> None:
        update(v1, v2)
        image.value = _png(figure)
    box.redraw = redraw
    for slider in sliders:
        slider.observe(lambda _change: redraw(sliders[0].value, sliders[1].value), names="value")
    return box


def _png(figure) -> bytes:
    """The picture on the figure's canvas as it stands, without drawing it again."""
    from PIL import Image
    width, height = figure.canvas.get_width_height(physical=True)
    picture = Image.frombuffer("RGBA", (width, height), figure.canvas.buffer_rgba(), "raw", "RGBA", 0, 1)
    buffer = io.BytesIO()
    picture.save(buffer, format="png", compress_level=1)  # a fast encoding: it is sent, not stored
    return buffer.getvalue()


def in_notebook() -> bool:
    """Whether this process is a Jupyter kernel, whose output goes to a notebook's cells (IPython's
    shell with a kernel: Jupyter, JupyterLab, VS Code, Colab). Imports nothing: a process that has not
    imported IPython is no kernel."""
    ipython = sys.modules.get("IPython")
    shell = ipython.get_ipython() if ipython is not None else None
    return getattr(shell, "kernel", None) is not None


def progress_bar(cfg: TrainConfig) -> ProgressBar | None:
    """The bar ``zenrl.train`` shows for a run of ``cfg``: in a notebook, with tqdm installed and progress
    asked for (``progress_every`` above 0); None elsewhere, where the learner's progress lines stay (one
    line rewritten in place on a terminal, a line each time into a pipe)."""
    if not cfg.progress_every or not in_notebook():
        return None
    try:
        from tqdm.auto import tqdm
    except ImportError:  # without zenrl[notebook]: the progress lines, as in a pipe
        return None
    return ProgressBar(cfg, tqdm)


@contextmanager
def lines_hidden(bar: ProgressBar | None):
    """While ``bar`` shows a run's progress, no progress lines are printed: not by this process, nor by the
    children a processes-mode run starts with its environment (``ZENRL_PROGRESS_BAR``)."""
    if bar is None:
        yield
        return
    with environment_variable(BAR_ENV, "1"):
        yield


class ProgressBar(Sink):
    """A run's progress as one bar (``tqdm.auto``: a widget where ipywidgets is installed) fed by the
    learner's metrics records: env steps of the budget, the rate and time left, and the mean return of
    the last 100 episodes, the algorithm's headline metrics, the weights version and the live actors.
    At the end it shows the result instead: the solve and the greedy evaluation; a widget's bar also
    prints it as a line of text, which a saved notebook shows where it cannot show the widget."""
    name = "the progress bar"

    def __init__(self, cfg: TrainConfig, tqdm_class):
        self.cfg, self.tqdm_class, self.bar = cfg, tqdm_class, None
        self.headline = get_algorithm(cfg.algo).headline_metrics

    def _bar(self, env_steps: int):
        if self.bar is None:  # at the first record: a resumed run's bar starts where its checkpoint was
            self.bar = self.tqdm_class(total=self.cfg.steps, initial=env_steps, unit="step", unit_scale=True,
                                       desc=f"{self.cfg.algo} seed {self.cfg.seed}", dynamic_ncols=True)
        return self.bar

    def record(self, record: MetricsRecord) -> None:
        if record.role != "learner" or record.kind != "live":  # the live metrics, about once a second
            return
        bar = self._bar(record.env_steps)
        bar.update(max(0, record.env_steps - bar.n))
        bar.set_postfix_str(self.postfix(record.values))

    def postfix(self, values: dict[str, float]) -> str:
        parts = [f"return(100) {values['recent_return']:.1f}"] if "recent_return" in values else []
        parts += [f"{label} {values[name]:.3f}" for name, label in self.headline if name in values]
        parts += [f"weights v{values.get('weights_version', 0):.0f}", f"actors {values.get('actors_alive', 0):.0f}"]
        return ", ".join(parts)

    def close(self, summary: dict | None) -> None:
        if summary is None:  # the run failed: its error says why
            if self.bar is not None:
                self.bar.close()
            return
        bar = self._bar(summary["env_steps"])
        bar.update(max(0, summary["env_steps"] - bar.n))
        if not summary.get("stopped_by"):  # it ended where it should, at its budget or its solve: a full bar
            bar.total = bar.n
            if hasattr(bar, "container"):  # tqdm.notebook's widget: its bar's length too
                bar.container.children[1].max = bar.n
        bar.set_postfix_str(result_text(summary), refresh=False)
        bar.close()
        if hasattr(bar, "container"):
            # A widget lives only in a running notebook: a saved one (GitHub, nbviewer) shows the text it
            # had when it first appeared, 0%. The result as a line of text stays with the cell.
            print(f"{bar.desc}: {result_text(summary)}; {summary['env_steps']:,} env steps in "
                  f"{summary['wall_s']:.1f} s", flush=True)


def result_text(summary: dict) -> str:
    """The result in one line, as the bar ends: the solve, the greedy evaluation, what stopped the run."""
    parts = [f"solved at {summary['solved_env_steps']:,} env steps" if summary["solved"] else "not solved"]
    if summary.get("eval_episodes"):
        parts.append(f"greedy {summary['eval_mean']:.1f} +/- {summary['eval_std']:.1f}")
    if summary.get("stopped_by"):
        parts.append(f"stopped by {summary['stopped_by']}")
    return ", ".join(parts)
