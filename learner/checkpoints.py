"""A learner's checkpoint: its file (torch.save's archive, under run_files.py's CHECKPOINT or BEST), what
it holds, the run's statistics it must hold before anything is built from it (its state is checked by
state_check.py), and the algorithm's updater built from one.

    checkpoint = read_checkpoint(run_dir / CHECKPOINT)   # counters, returns, generator state checked
    updater = load_updater(cfg, checkpoint)              # resume, zenrl.load: shapes checked, then built
    updater = seeded_updater(cfg, algorithm)             # a run's initial weights
    save_checkpoint(run_dir / CHECKPOINT, checkpoint_state(cfg, updater, stats))   # the learner loop
    restore(checkpoint, cfg, updater, stats, visited, run_dir)
"""
from __future__ import annotations

import io
import pickle
import zipfile
from collections.abc import Mapping
from pathlib import Path

import torch

from zenrl.actors.envs import SOLVE_WINDOW, env_info
from zenrl.algos import Algorithm, TrainConfig, get_algorithm
from zenrl.algos.algorithm import Updater
from zenrl.algos.config import MAX_COUNT

from .run_files import VISITED, RunFileError, atomic_write_bytes, check_regular_file
from .state_check import check_state, is_count, is_number, kind_of, shown
from .stats import RunStats
from .visited import VisitedStates, load_visited

# The run's statistics a checkpoint keeps, under these names (RunStats attributes)
COUNTERS = ("env_steps", "updates", "episodes", "version", "dropped_chunks", "solved_wall_s", "solved_env_steps")
OPTIONAL_COUNTERS = ("solved_wall_s", "solved_env_steps")  # None until the run solves


def seeded_updater(cfg: TrainConfig, algorithm: Algorithm) -> Updater:
    """The updater a run of ``cfg`` starts from: torch's generator seeded with the run's seed first, so
    every updater of one seed starts from the same weights."""
    torch.manual_seed(cfg.seed)
    return algorithm.make_updater(cfg, env_info(cfg.env_id, cfg.env_kwargs_dict))


def save_checkpoint(path: Path, state: dict) -> None:
    """``state`` holds only tensors, numbers, strings and containers, so it loads with weights_only=True."""
    buffer = io.BytesIO()
    torch.save(state, buffer)
    atomic_write_bytes(path, buffer.getvalue())


def load_checkpoint(path: Path) -> dict:
    """A checkpoint's state; RunFileError for a file that is missing, cut short, not a checkpoint, or
    holds anything but tensors, numbers, strings and containers (weights_only: no pickled objects)."""
    path = Path(path)
    check_regular_file(path)
    if path.exists() and not zipfile.is_zipfile(path):  # torch's reason would be about its pickle loader
        raise RunFileError(f"{path}: not a readable zenrl checkpoint (not the zip archive torch.save writes; "
                           "a checkpoint cut short, or another file under its name)")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise RunFileError(f"{path}: no such checkpoint") from None
    except pickle.UnpicklingError:  # weights_only's refusal of an object it would have to construct
        raise RunFileError(f"{path}: not a readable zenrl checkpoint (it holds pickled objects, which no zenrl "
                           "checkpoint does; they are not loaded)") from None
    except Exception as exc:  # torch raises whatever its unpickler or zip reader met
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise RunFileError(f"{path}: not a readable zenrl checkpoint ({reason[:200]})") from None
    if not isinstance(state, dict) or not {"config", "policy", "learner", "counters"} <= set(state):
        raise RunFileError(f"{path}: not a zenrl checkpoint (it lacks config, policy, learner or counters)")
    return state



def read_checkpoint(path: Path) -> dict:
    """``load_checkpoint``, and RunFileError naming the file unless what the run's statistics take from
    it has the types and ranges a run writes: its algorithm and config, counters, wall time, recent
    returns and torch's generator state."""
    checkpoint = load_checkpoint(path)
    problem = _statistics_problem(checkpoint)
    if problem:
        raise RunFileError(f"{path}: {problem}")
    return checkpoint


def _statistics_problem(checkpoint: dict) -> str | None:
    for name in ("config", "policy", "learner", "counters"):
        if not isinstance(checkpoint[name], Mapping):
            return f"its {name} is {kind_of(checkpoint[name])}, not a dict"
    algo = checkpoint.get("algo")
    if not isinstance(algo, str) or algo != checkpoint["config"].get("algo"):
        return f"its algo {shown(algo)} is not its config's, {shown(checkpoint['config'].get('algo'))}"
    counters = checkpoint["counters"]
    unknown = sorted(str(name) for name in counters if name not in COUNTERS)
    if unknown:
        return f"its counters hold {', '.join(unknown)}, which no run counts"
    for name in COUNTERS:
        if name not in counters:
            if name in OPTIONAL_COUNTERS:
                continue
            return f"its counters lack {name}"
        value = counters[name]
        if name in OPTIONAL_COUNTERS and value is None:
            continue
        if name == "solved_wall_s":
            if not is_number(value) or value < 0:
                return f"counters.solved_wall_s is {shown(value)}, not a time in seconds"
        elif not is_count(value):
            return f"counters.{name} is {shown(value)}, not a count (an integer in [0, {MAX_COUNT:.0e}])"
    if "wall_s" not in checkpoint or not is_number(checkpoint["wall_s"]) or checkpoint["wall_s"] < 0:
        return f"its wall_s is {shown(checkpoint.get('wall_s'))}, not a time in seconds"
    returns = checkpoint.get("recent_returns")
    if not isinstance(returns, (list, tuple)) or len(returns) > SOLVE_WINDOW or not all(is_number(r) for r in returns):
        return f"its recent_returns are not a list of at most {SOLVE_WINDOW} finite numbers"
    problem = _counters_disagree(counters, checkpoint["wall_s"], len(returns))
    if problem:
        return problem
    rng, expected = checkpoint.get("torch_rng"), torch.get_rng_state()
    if not isinstance(rng, torch.Tensor) or rng.dtype != expected.dtype or rng.shape != expected.shape:
        return f"its torch_rng is not torch's generator state (a {tuple(expected.shape)} {expected.dtype} tensor)"
    return None


def _counters_disagree(counters: Mapping, wall_s: float, recent: int) -> str | None:
    """What a run's counters cannot be together: fewer episodes than the recent returns kept, more
    episodes than env steps (each episode takes one at least), and a solve (both its counters, or
    neither) that comes after the env steps and wall time counted or before SOLVE_WINDOW episodes
    can have ended."""
    if counters["episodes"] < recent:
        return f"its counters count {counters['episodes']} episodes, fewer than its {recent} recent returns"
    if counters["episodes"] > counters["env_steps"]:
        return f"its counters count {counters['episodes']} episodes in {counters['env_steps']} env steps"
    solved_at, solved_s = counters.get("solved_env_steps"), counters.get("solved_wall_s")
    if (solved_at is None) != (solved_s is None):
        return "its counters hold one of solved_env_steps and solved_wall_s without the other"
    if solved_at is None:
        return None
    if not SOLVE_WINDOW <= solved_at <= counters["env_steps"] or counters["episodes"] < SOLVE_WINDOW:
        return (f"counters.solved_env_steps is {solved_at}: a run solves once {SOLVE_WINDOW} episodes have ended "
                f"(this one counts {counters['episodes']}), within the env steps it has seen ({counters['env_steps']})")
    if solved_s > wall_s:
        return f"counters.solved_wall_s is {solved_s:g}, later than its wall_s {wall_s:g}"
    return None


def load_updater(cfg: TrainConfig, checkpoint: dict) -> Updater:
    """``cfg``'s updater with the updater ("learner") and policy state of ``checkpoint`` (a ``read_checkpoint``
    result), built only once that state fits ``cfg`` (``check_state``); RunFileError saying what does
    not fit."""
    check_state(cfg, checkpoint)
    updater = get_algorithm(cfg.algo).make_updater(cfg, env_info(cfg.env_id, cfg.env_kwargs_dict))
    try:
        updater.load_state_dict(checkpoint["learner"])
        updater.policy.load_state_dict(checkpoint["policy"])
    except (KeyError, RuntimeError, ValueError, TypeError) as exc:
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise RunFileError(reason[:200]) from None
    return updater


def checkpoint_state(cfg: TrainConfig, updater: Updater, stats: RunStats) -> dict:
    """Everything a resumed learner needs, as tensors, numbers and strings (weights_only loads it); the
    updater's own state is under "learner"."""
    return {"algo": cfg.algo, "config": cfg.to_dict(), "policy": updater.policy.state_dict(),
            "learner": updater.state_dict(), "wall_s": stats.wall_s,
            "counters": {name: getattr(stats, name) for name in COUNTERS},
            "recent_returns": list(stats.recent_returns), "torch_rng": torch.get_rng_state()}


def restore(checkpoint: dict, cfg: TrainConfig, updater: Updater, stats: RunStats, visited: VisitedStates,
            run_dir: Path) -> None:
    """Continue from ``checkpoint`` (a ``read_checkpoint`` result): the updater's state, the counters,
    the recent returns, torch's generator, the visited states kept beside it, and the wall time.
    RunFileError when its state does not fit ``cfg`` (``check_state``)."""
    if checkpoint["algo"] != cfg.algo:
        raise ValueError(f"the checkpoint is of {checkpoint['algo']}, not {cfg.algo}")
    check_state(cfg, checkpoint)
    updater.load_state_dict(checkpoint["learner"])
    for name, value in checkpoint["counters"].items():
        setattr(stats, name, value)
    stats.recent_returns.extend(checkpoint["recent_returns"])
    torch.set_rng_state(checkpoint["torch_rng"])
    if (run_dir / VISITED).exists():
        visited.restore(load_visited(run_dir / VISITED, visited.sample.shape[1]))
    stats.wall_s = checkpoint["wall_s"]  # wall time continues too, on the stats' clock
