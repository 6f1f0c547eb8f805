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
angular velocities; ``angle_maps`` returns the arrays themselves. The curves are zenrl/curves.py's,
the maps zenrl/joint_maps.py's, the pair plot of visited states zenrl/visited_states.py's.
"""
from zenrl.curves import learning_curve, training_columns, training_curves
from zenrl.joint_maps import (
    angle_maps,
    draw_maps,
    has_angle_maps,
    live_maps,
    map_panels,
    maps,
    update_maps,
    velocity_bounds,
    velocity_grid,
)
from zenrl.panels import grid_shape
from zenrl.visited_states import visited_states

__all__ = ["angle_maps", "draw_maps", "grid_shape", "has_angle_maps", "learning_curve", "live_maps", "map_panels",
    "maps", "training_columns", "training_curves", "update_maps", "velocity_bounds", "velocity_grid",
    "visited_states"]
