"""``zenrl.explore``: the maps of an agent under two velocity sliders, in a Jupyter notebook.

Needs ipywidgets, the optional extra ``pip install 'zenrl[notebook]'``. The terminal's window with
sliders is ``zenrl explore RUN_DIR``.
"""
from __future__ import annotations

from zenrl import plots
from zenrl.api import Agent, Run


def explore(source: Run | Agent, resolution: int = 61, step: float = 0.25):
    """Sliders for dtheta1 and dtheta2 over Acrobot's velocity range that redraw ``zenrl.plots.maps``
    as they move. Returns the widget (a notebook shows it as the cell's value); its ``figure`` is the
    figure drawn last."""
    try:
        import ipywidgets as widgets
    except ImportError:
        raise ImportError("zenrl.explore needs ipywidgets: pip install 'zenrl[notebook]' "
                          "(in a terminal, zenrl explore RUN_DIR opens a window instead)") from None
    from IPython.display import display

    agent = source.agent() if isinstance(source, Run) else source
    max_v1, max_v2 = plots.ACROBOT_VELOCITY_BOUNDS
    sliders = [widgets.FloatSlider(value=0.0, min=-bound, max=bound, step=step, description=name,
                                   continuous_update=False)
               for name, bound in (("dtheta1", max_v1), ("dtheta2", max_v2))]
    output = widgets.Output()
    box = widgets.VBox([widgets.HBox(sliders), output])

    def redraw(_=None):
        box.figure = plots.maps(agent, sliders[0].value, sliders[1].value, resolution)
        with output:
            output.clear_output(wait=True)
            display(box.figure)
    for slider in sliders:
        slider.observe(redraw, names="value")
    redraw()
    return box
