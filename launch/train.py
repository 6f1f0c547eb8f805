"""The whole data flow of a training run, wired in one place.

    actors --TrajectoryChunk--> zenrl/<run>/traj/<actor>  --> learner
    learner --Weights--> zenrl/<run>/weights                --> actors
    learner --Progress--> zenrl/<run>/progress  (backpressure) --> actors
    learner --RunConfig--> zenrl/<run>/config  (for actors started on other machines)
    learner --Stop--> zenrl/<run>/control                   --> actors
    every role --Metrics--> zenrl/<run>/metrics/<role>/<id>  --> watchers

``inprocess`` runs all of it in one loop on one Zenoh session (no socket), in lockstep:
an actor catches up with the learner's newest weights and credit, publishes a chunk,
and the learner handles that chunk before anything else happens, so a seeded run is
reproducible. ``processes`` runs the learner and each actor in its own spawned process
over loopback TCP, where nothing waits for anything but credit.

``train`` is that wiring: ``prepare`` (rundir.py) checks everything and claims the run directory,
locking it for as long as ``train`` runs, then ``run_inprocess`` (lockstep.py) or ``run_processes``
(supervisor.py, whose children run ``learner_main`` and ``actor_main`` of roles.py) runs the roles
until the run ends. Both feed the run's metrics to ``sinks`` (sinks.py: a callback, a progress bar) and
to the ``--tensorboard`` writer, in this process.
"""
from __future__ import annotations

from zenrl.algos import TrainConfig
from zenrl.protocol.metrics_limits import metrics_limits

from .errors import TrainingError
from .rundir import prepare
from .runlock import RunLock
from .sinks import MetricsFeed, Sink
from .supervisor import run_processes
from .tensorboard import require_tensorboard, tensorboard_sink

__all__ = ["TrainingError", "train"]


def train(cfg: TrainConfig, resume: bool = False, overwrite: bool = False, sinks: tuple[Sink, ...] = ()) -> dict:
    """Train; with ``resume``, continue ``cfg.run_dir``'s run from its checkpoint (see resume_config);
    with ``overwrite``, replace a run that is in ``cfg.run_dir``. The run directory is locked until
    the run has ended: another run, resume or overwrite of it meanwhile is refused. ``sinks`` get every
    metrics record of the run as it comes (a sink that returns False stops it as Ctrl-C does)."""
    if cfg.tensorboard:
        require_tensorboard(cfg.tensorboard)  # before any run file is touched
    with RunLock() as lock:
        cfg = prepare(cfg, resume, overwrite, lock)
        feed = MetricsFeed([*sinks, tensorboard_sink(cfg)], limits=metrics_limits(cfg.to_dict()))
        if cfg.mode == "inprocess":
            from .lockstep import run_inprocess  # torch and both roles: the supervisor of processes needs neither
            return run_inprocess(cfg, resume, feed)
        return run_processes(cfg, resume, feed, lock)
