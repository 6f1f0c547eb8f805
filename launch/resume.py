"""Resuming a run: the rule for what a resume may be given (its own config: only the step budget may
grow, and the display settings change), and the config of the run in a directory, returned only once
everything a resume needs holds (config.json as the checkpoint's config, a checkpoint that fits it, a
sound metrics.csv). The command line and ``zenrl.train`` both go through ``check_resume_settings``
and ``resume_config``.
"""
from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from zenrl.actors.envs import env_info
from zenrl.algos import ConfigError, TrainConfig
from zenrl.algos.fields import flag_name
from zenrl.learner.best import read_best
from zenrl.learner.checkpoints import load_updater, read_checkpoint
from zenrl.learner.metrics_file import check_metrics
from zenrl.learner.metrics_log import MetricsLog
from zenrl.learner.run_files import BEST, CHECKPOINT, VISITED, RunFileError, read_json
from zenrl.learner.visited import load_visited

from .errors import TrainingError
from .options import config_from_dict, converted_settings, fits_here
from .runlock import in_use_error, is_locked

# Settings that change nothing a run learns, only what it shows: a resume takes new values for them.
# (zenrl.train's callback, and the command line's --json, choose output too, and are taken as well.)
DISPLAY_SETTINGS = frozenset({"progress_every", "tensorboard"})
# What a resume may be given: a larger step budget, and the display settings
RESUME_SETTINGS = frozenset({"steps"}) | DISPLAY_SETTINGS
# Where the run is and how it connects, which a copied or moved run may change in config.json: with
# RESUME_SETTINGS, the settings in which config.json may differ from the checkpoint's config
PLACE_SETTINGS = frozenset({"run_dir", "run_id", "listen", "zenoh_config"})


def check_resume_settings(names: Iterable[str], flag_style: bool) -> None:
    """A resume continues a run with its own config: of the settings given, only RESUME_SETTINGS may
    be. ``names`` are the flags given (with ``--resume`` itself, and ``--json`` and ``--quiet``, which
    only choose the output) when ``flag_style``, else the keyword settings of ``zenrl.train``; the
    error names the others in that style."""
    prefix = "--" if flag_style else ""
    allowed = ({"--resume", "--json", "--quiet"} | {flag for name in RESUME_SETTINGS for flag in _flags(name)}
               if flag_style else RESUME_SETTINGS)
    others = [name for name in names if name not in allowed]
    if not others:
        return
    dropped = " ".join(others) if flag_style else ", ".join(sorted(set(others)))
    display = ", ".join(prefix + flag_name(name).removeprefix("--") if flag_style else name
                        for name in sorted(DISPLAY_SETTINGS))
    raise ConfigError(f"{prefix}resume continues a run with its own config (only {prefix}steps may extend its "
                      f"budget, and {display} change only what it shows); drop {dropped}")


def _flags(name: str) -> tuple[str, str]:
    """A setting's flag, and the --no- form a true-or-false one has."""
    flag = flag_name(name)
    return flag, "--no-" + flag.removeprefix("--")


def display_settings(names: Iterable[str], values) -> dict:
    """Of the flags ``names`` given beside --resume, the DISPLAY_SETTINGS, as {setting: its value in
    ``values``, the parsed flags}."""
    given = set(names)
    return {name: getattr(values, name) for name in DISPLAY_SETTINGS if given & set(_flags(name))}


def resume_config(run_dir: str, steps: int | None = None, display: dict | None = None) -> TrainConfig:
    """The config of the run in ``run_dir``, once everything a resume needs is checked: config.json
    reads and validates (and fits this machine), the checkpoint reads and fits that config (algorithm,
    counters, every tensor's shape and finiteness), metrics.csv has this algorithm's header and sound
    rows, and visited.npz is a sample of this env's observations. Nothing is written before all of it holds.
    config.json differs from the checkpoint's config only in RESUME_SETTINGS and PLACE_SETTINGS.
    ``steps`` extends the budget; a run that finished is resumed only with it. ``display``: new values
    of DISPLAY_SETTINGS, as Python values or a flag's text."""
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
    _check_unchanged(cfg, checkpoint, path / CHECKPOINT)
    try:
        learner = load_updater(cfg, checkpoint)
    except RunFileError as exc:
        raise TrainingError(f"--resume {run_dir}: {CHECKPOINT} does not fit config.json ({exc})") from None
    check_metrics(path / "metrics.csv", MetricsLog.BASE_COLUMNS + tuple(
        n for n in learner.metric_names if n not in MetricsLog.BASE_COLUMNS))
    if (path / VISITED).exists():  # the resumed learner continues its sample
        load_visited(path / VISITED, env_info(cfg.env_id, cfg.env_kwargs_dict).obs_dim)
    if (path / BEST).exists():  # the resumed learner's best policy so far
        read_best(path / BEST, cfg)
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
    for name, value in converted_settings(type(cfg), display or {}).items():
        setattr(cfg, name, value)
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


def _check_unchanged(cfg: TrainConfig, checkpoint: dict, checkpoint_path: Path) -> None:
    """TrainingError naming the settings, when config.json (``cfg``) differs from the config of the
    checkpoint (a ``read_checkpoint`` result) in any but RESUME_SETTINGS and PLACE_SETTINGS: the run
    goes on as it ran, and config.json must describe the whole of it. A solved run that a resume told
    to train on (stop_when_solved turned off, see ``resume_config``) may not have checkpointed since."""
    try:
        saved = config_from_dict(checkpoint["config"]).validate().to_dict()
    except (ValueError, TypeError) as exc:
        raise RunFileError(f"{checkpoint_path}: its config: {exc}") from None
    solved = checkpoint["counters"].get("solved_env_steps") is not None
    changed = [(name, value, saved.get(name)) for name, value in cfg.to_dict().items()
               if name not in RESUME_SETTINGS | PLACE_SETTINGS and value != saved.get(name)
               and not (name == "stop_when_solved" and solved and saved[name] and not value)]
    if not changed:
        return
    shown = ", ".join(f"{name} ({_short(now)}; the checkpoint's {_short(then)})" for name, now, then in changed[:5])
    more = f" and {len(changed) - 5} more" if len(changed) > 5 else ""
    allowed = ", ".join(sorted(RESUME_SETTINGS | PLACE_SETTINGS))
    raise TrainingError(f"--resume {checkpoint_path.parent}: config.json differs from the run's {CHECKPOINT} in "
                        f"{shown}{more}: a resume continues the run as it ran, so put them back (only {allowed} "
                        "may differ)")


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 24 else text[:21] + "..."
