"""A learner's checkpoint: the names of the files a run keeps it in, what it holds, what a checkpoint
must hold before anything is built from it, and the learner built from one.

    checkpoint = read_checkpoint(run_dir / CHECKPOINT)   # counters, returns, generator state checked
    learner = load_learner(cfg, checkpoint)              # resume, zenrl.load: shapes checked, then built
    learner = seeded_learner(cfg, algorithm)             # a run's initial weights
    save_checkpoint(run_dir / CHECKPOINT, checkpoint_state(cfg, learner, stats))   # the learner loop
    restore(checkpoint, cfg, learner, stats, visited, run_dir)
"""
from __future__ import annotations

import math
import time
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from zenrl.actors.envs import SOLVE_WINDOW, env_info, return_bounds
from zenrl.algos import Algorithm, TrainConfig, get_algorithm
from zenrl.algos.adam import Adam
from zenrl.algos.algorithm import Learner
from zenrl.algos.config import MAX_COUNT
from zenrl.algos.lazy import lazy_import

from .run_files import RunFileError, load_checkpoint
from .stats import RunStats
from .visited import VisitedStates, load_visited

torch = lazy_import("torch")  # loaded by the first checkpoint read or written, never by CHECKPOINT's readers

CHECKPOINT = "checkpoint.pt"
VISITED = "visited.npz"
# The run's statistics a checkpoint keeps, under these names (RunStats attributes)
COUNTERS = ("env_steps", "updates", "episodes", "version", "dropped_chunks", "solved_wall_s", "solved_env_steps")
OPTIONAL_COUNTERS = ("solved_wall_s", "solved_env_steps")  # None until the run solves


def seeded_learner(cfg: TrainConfig, algorithm: Algorithm) -> Learner:
    """The learner a run of ``cfg`` starts from: torch's generator seeded with the run's seed first, so
    every learner of one seed starts from the same weights."""
    torch.manual_seed(cfg.seed)
    return algorithm.make_learner(cfg, env_info(cfg.env_id, cfg.env_kwargs_dict))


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
            return f"its {name} is {_kind(checkpoint[name])}, not a dict"
    algo = checkpoint.get("algo")
    if not isinstance(algo, str) or algo != checkpoint["config"].get("algo"):
        return f"its algo {_shown(algo)} is not its config's, {_shown(checkpoint['config'].get('algo'))}"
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
            if not _is_number(value) or value < 0:
                return f"counters.solved_wall_s is {_shown(value)}, not a time in seconds"
        elif not _is_count(value):
            return f"counters.{name} is {_shown(value)}, not a count (an integer in [0, {MAX_COUNT:.0e}])"
    if "wall_s" not in checkpoint or not _is_number(checkpoint["wall_s"]) or checkpoint["wall_s"] < 0:
        return f"its wall_s is {_shown(checkpoint.get('wall_s'))}, not a time in seconds"
    returns = checkpoint.get("recent_returns")
    if not isinstance(returns, (list, tuple)) or len(returns) > SOLVE_WINDOW or not all(_is_number(r) for r in returns):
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


def _check_returns(cfg: TrainConfig, checkpoint: dict) -> None:
    """RunFileError unless the recent returns are ones ``cfg``'s env gives (within ``return_bounds``)
    and agree with the solve: a run without a solve has no full window that reaches the env's
    threshold (the solve is noted as the window fills), and only an env with a threshold is solved."""
    info = env_info(cfg.env_id, cfg.env_kwargs_dict)  # the env as the run made it: its time limit bounds returns
    returns, counters = checkpoint["recent_returns"], checkpoint["counters"]
    bounds = return_bounds(info)
    # An actor's returns are rounded to float32: that much beyond a bound is let through
    low, high = bounds or (-math.inf, math.inf)
    slack = 1e-3 + 1e-6 * max(abs(low), abs(high)) if bounds else 0.0
    if returns and not low - slack <= min(returns) <= max(returns) <= high + slack:
        outside = next(r for r in returns if not low - slack <= r <= high + slack)
        raise RunFileError(f"recent_returns hold {outside:g}, outside [{bounds[0]:g}, {bounds[1]:g}], the returns "
                           f"{cfg.env_id} gives")
    solved = counters.get("solved_env_steps") is not None
    if solved and info.reward_threshold is None:
        raise RunFileError(f"its counters say solved, and {cfg.env_id} has no reward threshold to solve")
    if (not solved and info.reward_threshold is not None and len(returns) == SOLVE_WINDOW
            and np.mean(returns) >= info.reward_threshold):  # as RunStats notes the solve
        raise RunFileError(f"its last {SOLVE_WINDOW} returns reach {cfg.env_id}'s threshold "
                           f"{info.reward_threshold:g}, yet its counters say it never solved")


def load_learner(cfg: TrainConfig, checkpoint: dict) -> Learner:
    """``cfg``'s learner with the learner and policy state of ``checkpoint`` (a ``read_checkpoint``
    result), built only once that state fits ``cfg`` (``check_state``); RunFileError saying what does
    not fit."""
    check_state(cfg, checkpoint)
    learner = get_algorithm(cfg.algo).make_learner(cfg, env_info(cfg.env_id, cfg.env_kwargs_dict))
    try:
        learner.load_state_dict(checkpoint["learner"])
        learner.policy.load_state_dict(checkpoint["policy"])
    except (KeyError, RuntimeError, ValueError, TypeError) as exc:
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise RunFileError(reason[:200]) from None
    return learner


def check_state(cfg: TrainConfig, checkpoint: dict) -> None:
    """RunFileError saying what does not fit, unless the policy's and the learner's state in
    ``checkpoint`` are what ``cfg``'s learner holds: the same names, tensors of the same shapes and
    dtypes with finite values, numbers where it has numbers. The learner it is compared with is built
    on the meta device, which allocates no tensor, so a checkpoint that does not fit costs nothing."""
    _check_returns(cfg, checkpoint)
    with torch.device("meta"):
        reference = get_algorithm(cfg.algo).make_learner(cfg, env_info(cfg.env_id, cfg.env_kwargs_dict))
    optimizers = {name: part for name, part in vars(reference).items() if isinstance(part, Adam)}
    learner, expected, counters = checkpoint["learner"], reference.state_dict(), getattr(reference, "counters", ())
    _check_like(checkpoint["policy"], reference.policy.state_dict(), "policy", {})
    missing = [name for name in expected if name not in learner] if isinstance(learner, Mapping) else []
    if missing and set(missing) <= set(counters):  # every network and optimiser is there: a learner of before
        raise RunFileError(f"learner lacks {missing[0]}, which this version of zenrl counts: a checkpoint "
                           "of an older version resumes, evaluates and loads with that version")
    _check_like(learner, expected, "learner", optimizers)
    _check_learner_counters(learner, counters, checkpoint.get("counters", {}).get("env_steps"))


def _check_learner_counters(state: dict, names: tuple[str, ...], run_env_steps) -> None:
    """The numbers a learner counts (``SavesParts.counters``) are at most MAX_COUNT, as a run's are, and
    its count of env steps learned from is at most the env steps the run has seen: a learning-rate
    schedule divides by them, and a larger count would end the run's learning without a word."""
    for name in names:
        value = state[name]
        if not 0 <= value <= MAX_COUNT:
            raise RunFileError(f"learner.{name} is {_shown(value)}, not a count (a number in [0, {MAX_COUNT:.0e}])")
        if name == "env_steps_learned" and _is_count(run_env_steps) and value > run_env_steps:
            raise RunFileError(f"learner.env_steps_learned is {value}, more than the run's {run_env_steps} env steps")


# What a run's observation normalizer can hold: a variance and a count >= 0, 1/sqrt(var + eps) > 0 (and
# at most 1/sqrt(eps)); outside these, its outputs (and the actors' acting) overflow
NORMALIZER_RANGES = {"var": (0.0, math.inf), "count": (0.0, math.inf), "inv_std": (1e-30, 1.001e4)}


def _check_like(value, reference, where: str, optimizers: dict) -> None:
    """``value`` has the structure of ``reference``: see ``check_state``. ``optimizers``: the reference
    learner's optimisers by the name its state gives them."""
    if isinstance(reference, torch.Tensor):
        if not isinstance(value, torch.Tensor):
            raise RunFileError(f"{where} is {_kind(value)}, not a tensor")
        if value.shape != reference.shape or value.dtype != reference.dtype:
            raise RunFileError(f"{where} is a {_tensor(value)} tensor where the config makes {_tensor(reference)}")
        _check_finite(value, where)
        name = where.rsplit(".", 1)[-1]
        if where.rsplit(".", 2)[-2:-1] == ["normalizer"] and name in NORMALIZER_RANGES:
            low, high = NORMALIZER_RANGES[name]
            if not bool(((value >= low) & (value <= high)).all()):
                raise RunFileError(f"{where} holds values outside [{low:g}, {high:g}], which no run's normalizer makes")
    elif isinstance(reference, Mapping):
        if not isinstance(value, Mapping):
            raise RunFileError(f"{where} is {_kind(value)}, not a dict")
        if set(reference) == {"state", "param_groups"}:
            optimizer = optimizers.get(where.rsplit(".", 1)[-1])
            _check_optimizer(value, reference, where, optimizer)
            return
        missing, extra = [k for k in reference if k not in value], [k for k in value if k not in reference]
        if missing or extra:
            raise RunFileError(f"{where} lacks {missing[0]}" if missing else
                               f"{where} holds {_shown(extra[0])}, which the config's learner has not")
        for key, part in reference.items():
            _check_like(value[key], part, f"{where}.{key}", optimizers)
    elif isinstance(reference, (list, tuple)):
        if not isinstance(value, (list, tuple)) or len(value) != len(reference):
            raise RunFileError(f"{where} is {_shown(value)}, not {len(reference)} items")
        for i, (item, part) in enumerate(zip(value, reference)):
            _check_like(item, part, f"{where}[{i}]", optimizers)
    elif isinstance(reference, bool):
        if not isinstance(value, bool):
            raise RunFileError(f"{where} is {_shown(value)}, not true or false")
    elif isinstance(reference, int):
        if not isinstance(value, int) or isinstance(value, bool) or value < 0:
            raise RunFileError(f"{where} is {_shown(value)}, not a count")
    elif isinstance(reference, float):
        if not _is_number(value):
            raise RunFileError(f"{where} is {_shown(value)}, not a finite number")
    elif isinstance(reference, str):
        if not isinstance(value, str):
            raise RunFileError(f"{where} is {_shown(value)}, not a string")
    elif value is not None and reference is None:
        raise RunFileError(f"{where} is {_shown(value)}, where the config's learner has nothing")


def _check_optimizer(value: Mapping, reference: Mapping, where: str, optimizer) -> None:
    """An optimiser's state: parameter groups over the reference's parameters with finite numbers for
    its hyperparameters, and per parameter, finite tensors of that parameter's shape (``step``: one
    number). Torch's own load_state_dict takes the flags and options that differ between its versions."""
    groups, states = value.get("param_groups"), value.get("state")
    if not isinstance(groups, (list, tuple)) or not isinstance(states, Mapping):
        raise RunFileError(f"{where} is not an optimiser's state (its state and param_groups)")
    if len(groups) != len(reference["param_groups"]):
        raise RunFileError(f"{where} has {len(groups)} parameter groups where the config's has "
                           f"{len(reference['param_groups'])}")
    for i, (group, ref_group) in enumerate(zip(groups, reference["param_groups"])):
        if not isinstance(group, Mapping) or group.get("params") != ref_group["params"]:
            raise RunFileError(f"{where}.param_groups[{i}] is not over the config's network's parameters")
        for key, ref_value in ref_group.items():
            if _is_number(ref_value) or isinstance(ref_value, tuple):  # lr, eps, betas: what each step uses
                if key not in group:
                    raise RunFileError(f"{where}.param_groups[{i}] lacks {key}")
                numbers = group[key] if isinstance(ref_value, tuple) else (group[key],)
                most = 1.0 if key in ("lr", "betas") else math.inf  # as the config's learning rates are bounded
                if not isinstance(numbers, (list, tuple)) or not all(_is_number(n) and 0 <= n <= most
                                                                     for n in numbers):
                    raise RunFileError(f"{where}.param_groups[{i}].{key} is {_shown(group[key])}, not a finite "
                                       f"number >= 0{'' if most == math.inf else f' and <= {most:g}'}")
    shapes = None if optimizer is None else [p.shape for g in optimizer.param_groups for p in g["params"]]
    indices = {index for group in reference["param_groups"] for index in group["params"]}
    for index, state in states.items():
        if index not in indices or not isinstance(state, Mapping):
            raise RunFileError(f"{where}.state holds {_shown(index)}, which is not one of the config's parameters")
        for name, tensor in state.items():
            at = f"{where}.state[{index}].{name}"
            if not isinstance(tensor, torch.Tensor) or not tensor.is_floating_point():
                raise RunFileError(f"{at} is {_kind(tensor)}, not a tensor of numbers")
            expected = torch.Size([]) if name == "step" else None if shapes is None else shapes[index]
            if expected is not None and tensor.shape != expected:
                raise RunFileError(f"{at} is a {_tensor(tensor)} tensor where the config's parameter makes "
                                   f"{'x'.join(map(str, expected)) or 'a scalar'}")
            _check_finite(tensor, at)
            if name in ("exp_avg_sq", "step") and bool((tensor < 0).any()):
                raise RunFileError(f"{at} holds negative values, which Adam never makes")


def _check_finite(tensor: torch.Tensor, where: str) -> None:
    if tensor.is_floating_point() and not bool(torch.isfinite(tensor).all()):
        raise RunFileError(f"{where} holds NaN or infinite values")


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _is_count(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and 0 <= value <= MAX_COUNT


def _kind(value) -> str:
    name = type(value).__name__
    return "None" if value is None else f"{'an' if name[0] in 'aeiou' else 'a'} {name}"


def _shown(value) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _tensor(tensor: torch.Tensor) -> str:
    shape = "x".join(str(n) for n in tensor.shape) or "scalar"
    return f"{shape} {str(tensor.dtype).removeprefix('torch.')}"


def checkpoint_state(cfg: TrainConfig, learner: Learner, stats: RunStats) -> dict:
    """Everything a resumed learner needs, as tensors, numbers and strings (weights_only loads it)."""
    return {"algo": cfg.algo, "config": cfg.to_dict(), "policy": learner.policy.state_dict(),
            "learner": learner.state_dict(), "wall_s": stats.wall_s,
            "counters": {name: getattr(stats, name) for name in COUNTERS},
            "recent_returns": list(stats.recent_returns), "torch_rng": torch.get_rng_state()}


def restore(checkpoint: dict, cfg: TrainConfig, learner: Learner, stats: RunStats, visited: VisitedStates,
            run_dir: Path) -> None:
    """Continue from ``checkpoint`` (a ``read_checkpoint`` result): the learner's state, the counters,
    the recent returns, torch's generator, the visited states kept beside it, and the wall time.
    RunFileError when its state does not fit ``cfg`` (``check_state``)."""
    if checkpoint["algo"] != cfg.algo:
        raise ValueError(f"the checkpoint is of {checkpoint['algo']}, not {cfg.algo}")
    check_state(cfg, checkpoint)
    learner.load_state_dict(checkpoint["learner"])
    for name, value in checkpoint["counters"].items():
        setattr(stats, name, value)
    stats.recent_returns.extend(checkpoint["recent_returns"])
    torch.set_rng_state(checkpoint["torch_rng"])
    if (run_dir / VISITED).exists():
        visited.restore(load_visited(run_dir / VISITED, visited.sample.shape[1]))
    stats.start = time.monotonic() - checkpoint["wall_s"]  # wall time continues too
