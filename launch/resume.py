"""Resuming a run: the rule for what a resume may be given (its own config, only the step budget may
grow), and the config of the run in a directory, returned only once everything a resume needs holds
(config.json, a checkpoint that fits it, a sound metrics.csv). The command line and ``zenrl.train``
both go through ``check_resume_settings`` and ``resume_config``.
"""
from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from zenrl.actors.envs import env_info
from zenrl.algos import ConfigError, TrainConfig
from zenrl.learner.checkpoints import CHECKPOINT, VISITED, load_learner, read_checkpoint
from zenrl.learner.run_files import MetricsLog, RunFileError, check_metrics, read_json
from zenrl.learner.visited import load_visited

from .errors import TrainingError
from .options import config_from_dict, fits_here
from .runlock import in_use_error, is_locked


def check_resume_settings(names: Iterable[str], flag_style: bool) -> None:
    """A resume continues a run with its own config: of the settings given, only the step budget may
    be. ``names`` are the flags given (``--steps``, with ``--resume`` itself and ``--json``, which only
    chooses the output) when ``flag_style``, else the keyword settings of ``zenrl.train`` (``steps``);
    the error names the others in that style."""
    prefix = "--" if flag_style else ""
    allowed = ("--resume", "--steps", "--json") if flag_style else ("steps",)
    others = [name for name in names if name not in allowed]
    if not others:
        return
    dropped = " ".join(others) if flag_style else ", ".join(sorted(set(others)))
    raise ConfigError(f"{prefix}resume continues a run with its own config (only {prefix}steps may extend its "
                      f"budget); drop {dropped}")


def resume_config(run_dir: str, steps: int | None = None) -> TrainConfig:
    """The config of the run in ``run_dir``, once everything a resume needs is checked: config.json
    reads and validates (and fits this machine), the checkpoint reads and fits that config (algorithm,
    counters, every tensor's shape and finiteness), metrics.csv has this algorithm's header and sound
    rows, and visited.npz is a sample of this env's observations. Nothing is written before all of it holds.
    ``steps`` extends the budget; a run that finished is resumed only with it."""
    path = Path(run_dir)
    if not path.is_dir():
        raise TrainingError(f"--resume {run_dir}: no such run directory")
    if is_locked(path):
        raise in_use_error("--resume", path)
    if not (path / CHECKPOINT).exists():
        if not (path / "config.json").exists():
            raise TrainingError(f"--resume {run_dir}: not a run directory (no config.json)")
        raise TrainingError(f"--resume {run_dir}: no {CHECKPOINT} yet (the first one is written after "
                            "--checkpoint-every seconds), so there is nothing to resume")
    cfg = config_from_run_file(path / "config.json")
    checkpoint = read_checkpoint(path / CHECKPOINT)
    if checkpoint["config"].get("algo") != cfg.algo:
        raise TrainingError(f"--resume {run_dir}: {CHECKPOINT} is a {checkpoint['config'].get('algo')!r} "
                            f"checkpoint, config.json says {cfg.algo!r}")
    try:
        learner = load_learner(cfg, checkpoint)
    except RunFileError as exc:
        raise TrainingError(f"--resume {run_dir}: {CHECKPOINT} does not fit config.json ({exc})") from None
    check_metrics(path / "metrics.csv", MetricsLog.BASE_COLUMNS + tuple(
        n for n in learner.metric_names if n not in MetricsLog.BASE_COLUMNS))
    if (path / VISITED).exists():  # the resumed learner continues its sample
        load_visited(path / VISITED, env_info(cfg.env_id).obs_dim)
    done = int(checkpoint["counters"]["env_steps"])
    summary = read_json(path / "summary.json") if (path / "summary.json").exists() else None
    finished = summary is not None and summary.get("stopped_by") is None
    if steps is None and finished:
        raise TrainingError(f"--resume {run_dir}: the run has already finished ({done:,} env steps, "
                            f"{'solved' if summary.get('solved') else 'not solved'}); give --steps N above "
                            f"{done:,} to train on")
    if steps is not None:
        if steps <= done:
            raise TrainingError(f"--steps {steps}: the run has done {done:,} env steps already; give more")
        cfg.steps = steps
        if summary is not None and summary.get("solved") and cfg.stop_when_solved:
            cfg.stop_when_solved = False  # it would stop again at once: the new budget is what was asked for
    cfg.run_dir = str(path)
    if cfg.mode == "processes":
        cfg.listen = ""  # the old endpoint may be taken now; choose again
    return cfg.validate()


def config_from_run_file(path: Path) -> TrainConfig:
    """A validated config from a config.json, one that fits this machine (``fits_here``): the config
    resumes a run here, and the checkpoint's learner is built from it. Errors name the file."""
    values = read_json(path)
    try:
        return fits_here(config_from_dict(values))
    except (ValueError, TypeError) as exc:
        raise RunFileError(f"{path}: {exc}") from None
