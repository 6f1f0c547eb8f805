"""zenrl: a distributed actor-learner trainer for deep RL over Eclipse Zenoh.

From Python or a notebook::

    import zenrl
    run = zenrl.train(algo="ppo", mode="inprocess", stop_when_solved=True)   # a zenrl.Run
    agent = zenrl.load(run.run_dir)                                          # a zenrl.Agent
    agent.predict(obs)                                                       # greedy action
    zenrl.evaluate(agent, episodes=100)                                      # mean, std, returns
    zenrl.plots.maps(agent, v1=0.0, v2=0.0)                                  # a matplotlib Figure
    zenrl.explore(agent)                                                     # sliders (zenrl[notebook])
    zenrl.render(agent)                                                      # an animated greedy episode
    table, runs = zenrl.sweep("dqn", {"gamma": [0.99, 0.9]}, seeds=2)       # and zenrl.compare

The names load on first use, so ``import zenrl`` itself imports neither torch nor matplotlib, and it
never selects a matplotlib backend.
"""
import time as _time

_first_line_at = _time.time()  # when this interpreter began running zenrl: a moment of protocol/spans.py

from importlib import import_module  # noqa: E402
from importlib.metadata import PackageNotFoundError  # noqa: E402
from importlib.metadata import version as _version  # noqa: E402

try:
    __version__ = _version("zenrl")
except PackageNotFoundError:  # imported from a source tree that was never installed
    __version__ = "0+unknown"

_EXPORTS = {"train": "zenrl.api", "Run": "zenrl.runs", "Agent": "zenrl.runs", "load": "zenrl.runs",
            "evaluate": "zenrl.api", "Evaluation": "zenrl.api", "compare": "zenrl.grids", "sweep": "zenrl.grids",
            "render": "zenrl.animate", "Rendering": "zenrl.animate",
            "ConfigError": "zenrl.algos.fields", "explore": "zenrl.notebook", "TrainingError": "zenrl.launch.errors",
            "RunFileError": "zenrl.learner.run_files"}
_SUBMODULES = {"plots"}

__all__ = ["Agent", "ConfigError", "Evaluation", "Rendering", "Run", "RunFileError", "TrainingError", "compare",
           "evaluate", "explore", "load", "plots", "render", "sweep", "train", "__version__"]


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(import_module(_EXPORTS[name]), name)
    elif name in _SUBMODULES:
        value = import_module(f"zenrl.{name}")
    else:
        raise AttributeError(f"module 'zenrl' has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
