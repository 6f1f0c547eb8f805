"""``zenrl.explore``: the maps of an agent under two velocity sliders, in a Jupyter notebook.

Needs ipywidgets, the optional extra ``pip install 'zenrl[notebook]'``. The terminal's window with
sliders is ``zenrl explore RUN_DIR``.

The maps are drawn once; a slider's move puts the new arrays into the same figure and renders it
into an ``ipywidgets.Image``. Nothing is displayed or cleared from a callback: the cell's one output
is the widget itself, which a notebook executed headless (nbclient, nbconvert) records and moves past.
"""
from __future__ import annotations

import base64
import io

from zenrl import plots
from zenrl.api import Agent, Run

DPI = 72  # of the picture a slider's move renders: a smaller one renders sooner
SCALE = 0.8  # of the size of zenrl.plots.maps, so the figure fits a notebook's width


def explore(source: Run | Agent, resolution: int = 61, step: float = 0.25):
    """Sliders for dtheta1 and dtheta2 over Acrobot's velocity range that redraw the maps of
    ``zenrl.plots.maps`` in place as they move. Returns the widget (a notebook shows it as the cell's
    value; where no widget can show, as in a notebook rendered to HTML without its widget state, it
    shows the maps as a PNG). Its ``figure`` is the figure drawn, and ``redraw(v1, v2)`` what a slider's
    move does."""
    try:
        import ipywidgets as widgets
    except ImportError:
        raise ImportError("zenrl.explore needs ipywidgets: pip install 'zenrl[notebook]' "
                          "(in a terminal, zenrl explore RUN_DIR opens a window instead)") from None

    class Explorer(widgets.VBox):
        def _repr_mimebundle_(self, **kwargs):
            bundle = super()._repr_mimebundle_(**kwargs)
            return {**bundle, "image/png": base64.b64encode(self.image.value).decode("ascii")}

    agent = source.agent() if isinstance(source, Run) else source
    figure, update = plots.live_maps(agent, 0.0, 0.0, resolution, scale=SCALE, dpi=DPI)
    max_v1, max_v2 = plots.ACROBOT_VELOCITY_BOUNDS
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
