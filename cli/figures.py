"""What ``zenrl plot``, ``zenrl explore`` and ``zenrl render`` do with the figures of ``zenrl.plots``:
save them as PNGs, show the maps in a window with velocity sliders, animate greedy episodes.

    run = zenrl.Run("runs/ppo-seed0-...")
    plot_run(run, out_dir)                      # every PNG below
    explore(run.agent())                        # a window (pyplot, so the command picks the backend)

``run_figures`` is what the three commands do with their flags.
"""
from __future__ import annotations

import io
import json
import os
import sys
from pathlib import Path

import matplotlib
import matplotlib.pyplot as plt

from zenrl import api, plots
from zenrl.algos import ConfigError
from zenrl.animate import animation_writer, render
from zenrl.api import Agent, Run
from zenrl.launch.errors import TrainingError
from zenrl.learner.run_files import CHECKPOINT, atomic_write_bytes

DPI = 100
WINDOW_INCHES = (13.5, 9.0)  # the explorer fits a 1400 x 1000 screen at 100 dpi, frame and all


def explore(agent: Agent, show: bool = True, resolution: int = 61):
    """A window with sliders for the two angular velocities that redraws every map as they move.
    Returns (figure, sliders, redraw) so a test can move a slider headless."""
    from matplotlib.widgets import Slider
    maps = plots.angle_maps(agent, 0.0, 0.0, resolution)
    panels = plots.map_panels(maps, agent)
    rows, cols = plots.grid_shape(len(panels))
    scale = min(1.0, WINDOW_INCHES[0] / (4.6 * cols), (WINDOW_INCHES[1] - 1.2) / (3.8 * rows))
    fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols * scale, 3.8 * rows * scale + 1.2), squeeze=False)
    fig.subplots_adjust(left=0.06, right=0.94, top=0.9, bottom=0.2, hspace=0.5, wspace=0.6)
    images = plots.draw_maps(list(axes.flat), panels)
    for ax in axes.flat[len(panels):]:
        ax.axis("off")
    max_v1, max_v2 = plots.velocity_bounds(agent)
    sliders = (Slider(fig.add_axes((0.15, 0.07, 0.7, 0.025)), "dtheta1 (rad/s)", -max_v1, max_v1, valinit=0.0),
               Slider(fig.add_axes((0.15, 0.03, 0.7, 0.025)), "dtheta2 (rad/s)", -max_v2, max_v2, valinit=0.0))
    title = fig.suptitle(agent.title)

    def redraw(_=None):
        plots.update_maps(images, plots.map_panels(plots.angle_maps(agent, sliders[0].val, sliders[1].val,
                                                                     resolution), agent))
        title.set_text(f"{agent.title}\ndtheta1 = {sliders[0].val:.2f}, dtheta2 = {sliders[1].val:.2f} rad/s")
        fig.canvas.draw_idle()
    for slider in sliders:
        slider.on_changed(redraw)
    if show:
        plt.show()
    return fig, sliders, redraw


def render_episodes(agent: Agent, out: Path, episodes: int = 1, seed: int = 0, max_steps: int = 500,
                    fps: int = 15) -> dict:
    """Greedy episodes as an animation in ``out`` (``zenrl.render``)."""
    print("zenrl render: drawing the frames ...", file=sys.stderr, flush=True)
    result = render(agent, out, episodes, seed, max_steps, fps)
    return {"path": str(result.path), "frames": result.frames, "returns": result.returns}


# --- all of it ------------------------------------------------------------------------

def plot_run(run: Run, out_dir: Path, window: int = 100, v1: float = 0.0, v2: float = 0.0,
             velocity_grid: bool = False) -> list[Path]:
    """Every figure of ``zenrl.plots`` that applies to the run, saved as PNGs in ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    figures = {"learning_curve.png": lambda: plots.learning_curve(run, window),
               "training_curves.png": lambda: plots.training_curves(run)}
    if not (run.run_dir / CHECKPOINT).exists():
        print(f"zenrl plot: no maps: {run.run_dir} has no {CHECKPOINT} yet (the first one is written after "
              "--checkpoint-every seconds)", file=sys.stderr)
    elif plots.has_angle_maps(run.config["env_id"]):
        agent = run.agent()
        figures["maps.png"] = lambda: plots.maps(agent, v1, v2)
        if velocity_grid:
            figures["maps_velocity_grid.png"] = lambda: plots.velocity_grid(agent)
    else:
        print(f"zenrl plot: no maps: they are drawn over two joint angles, and the record of "
              f"{run.config['env_id']} has none (docs/python.md: an env's record)", file=sys.stderr)
    visited = run.visited
    if visited is not None and len(visited["observations"]):
        figures["visited_states.png"] = lambda: plots.visited_states(run, v1, v2)
    written = []
    for number, (name, make) in enumerate(figures.items(), start=1):
        print(f"zenrl plot: [{number}/{len(figures)}] {name} ...", file=sys.stderr, flush=True)
        written.append(save(make(), out_dir / name))
    atomic_write_bytes(out_dir / "figures.json", (json.dumps([str(p) for p in written], indent=2) + "\n").encode())
    return written


def save(fig, out: Path) -> Path:
    """The figure as a PNG in ``out``, written as the run files are (a temporary file renamed over it), so a
    symlink planted at ``out`` is replaced, never written through."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=DPI, bbox_inches="tight")
    atomic_write_bytes(out, buffer.getvalue())
    return out


def run_figures_dir(run_dir: Path) -> Path:
    """RUN_DIR/figures, where ``zenrl plot`` writes by default: a directory of the run's own, never a
    symlink to somewhere else (TrainingError, before anything is drawn)."""
    out = Path(run_dir) / "figures"
    if out.is_symlink() or (out.exists() and not out.is_dir()):
        raise TrainingError(f"{out} is {'a symbolic link' if out.is_symlink() else 'not a directory'}, not the "
                            "run's own folder of figures: remove it, or give --out")
    return out


# --- the commands -------------------------------------------------------------------------

def run_figures(args) -> None:
    """``zenrl plot``, ``zenrl explore`` or ``zenrl render`` (``args.command``) with its flags."""
    headless = not os.environ.get("DISPLAY") and sys.platform.startswith("linux")
    if args.command == "explore" and headless:
        raise TrainingError("zenrl explore needs a display; headless, use zenrl plot --velocity-grid")
    if args.command != "explore":
        matplotlib.use("Agg")  # these write files; only the command line chooses a backend, never zenrl itself
    try:
        if args.command == "render":
            for flag, value in (("--episodes", args.episodes), ("--max-steps", args.max_steps)):
                if value < 1:
                    raise ConfigError(f"{flag} must be > 0, got {value}")
            animation_writer(Path(args.out), fps=15)  # an MP4 without ffmpeg is refused before any work
            result = render_episodes(api.load(args.path), Path(args.out), args.episodes, args.seed, args.max_steps)
            print(f"zenrl render: {result['frames']} frames of {args.episodes} greedy episode(s) (returns "
                  f"{', '.join(f'{r:.0f}' for r in result['returns'])}) -> {args.out}")
            return
        if args.command == "plot" and args.window < 1:
            raise ConfigError(f"--window must be at least 1 episode, got {args.window}")
        run = Run(args.run_dir)
        if args.command == "explore":
            explore(run.agent())
            return
        out = Path(args.out) if args.out else run_figures_dir(args.run_dir)
        for path in plot_run(run, out, args.window, args.v1, args.v2, args.velocity_grid):
            print(path)
    except OSError as exc:  # a missing run, an --out that is a file, a folder that cannot be made
        raise TrainingError(f"{exc.filename or ''}: {exc.strerror}" if exc.strerror else str(exc)) from None
