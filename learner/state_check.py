"""Whether a checkpoint's state fits a run's config, checked before anything is built from it: the
policy's and the updater's state (the checkpoint's "learner": names, shapes, dtypes, finite values,
optimiser state, counts) and the recent returns the run's env can give.

    check_state(cfg, checkpoint)   # RunFileError saying what does not fit
"""
from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import torch

from zenrl.actors.envs import SOLVE_WINDOW, env_info, return_bounds
from zenrl.algos import TrainConfig, get_algorithm
from zenrl.algos.adam import Adam
from zenrl.algos.config import MAX_COUNT

from .run_files import RunFileError


def check_state(cfg: TrainConfig, checkpoint: dict) -> None:
    """RunFileError saying what does not fit, unless the policy's and the updater's state in
    ``checkpoint`` are what ``cfg``'s updater holds: the same names, tensors of the same shapes and
    dtypes with finite values, numbers where it has numbers. The updater it is compared with is built
    on the meta device, which allocates no tensor, so a checkpoint that does not fit costs nothing."""
    _check_returns(cfg, checkpoint)
    with torch.device("meta"):
        reference = get_algorithm(cfg.algo).make_updater(cfg, env_info(cfg.env_id, cfg.env_kwargs_dict))
    optimizers = {name: part for name, part in vars(reference).items() if isinstance(part, Adam)}
    state, expected, counters = checkpoint["learner"], reference.state_dict(), getattr(reference, "counters", ())
    _check_like(checkpoint["policy"], reference.policy.state_dict(), "policy", {})
    missing = [name for name in expected if name not in state] if isinstance(state, Mapping) else []
    if missing and set(missing) <= set(counters):  # every network and optimiser is there: an updater of before
        raise RunFileError(f"learner lacks {missing[0]}, which this version of zenrl counts: a checkpoint "
                           "of an older version resumes, evaluates and loads with that version")
    _check_like(state, expected, "learner", optimizers)
    _check_updater_counters(state, counters, checkpoint.get("counters", {}).get("env_steps"))


def _check_updater_counters(state: dict, names: tuple[str, ...], run_env_steps) -> None:
    """The numbers an updater counts (``SavesParts.counters``) are at most MAX_COUNT, as a run's are, and
    its count of env steps learned from is at most the env steps the run has seen: a learning-rate
    schedule divides by them, and a larger count would end the run's learning without a word."""
    for name in names:
        value = state[name]
        if not 0 <= value <= MAX_COUNT:
            raise RunFileError(f"learner.{name} is {shown(value)}, not a count (a number in [0, {MAX_COUNT:.0e}])")
        if name == "env_steps_learned" and is_count(run_env_steps) and value > run_env_steps:
            raise RunFileError(f"learner.env_steps_learned is {value}, more than the run's {run_env_steps} env steps")


# What a run's running statistics can hold, by the module that keeps them: the observation normalizer a
# variance and a count >= 0, 1/sqrt(var + eps) > 0 (and at most 1/sqrt(eps)), outside which its outputs (and
# the actors' acting) overflow; the return scale of --value-norm returns a variance and a count >= 0, below
# which the critic's values are not numbers
STATISTICS_RANGES = {
    "normalizer": {"var": (0.0, math.inf), "count": (0.0, math.inf), "inv_std": (1e-30, 1.001e4)},
    "return_scale": {"var": (0.0, math.inf), "count": (0.0, math.inf)},
}


def _check_like(value, reference, where: str, optimizers: dict) -> None:
    """``value`` has the structure of ``reference``: see ``check_state``. ``optimizers``: the reference
    updater's optimisers by the name its state gives them."""
    if isinstance(reference, torch.Tensor):
        if not isinstance(value, torch.Tensor):
            raise RunFileError(f"{where} is {kind_of(value)}, not a tensor")
        if value.shape != reference.shape or value.dtype != reference.dtype:
            raise RunFileError(f"{where} is a {_tensor(value)} tensor where the config makes {_tensor(reference)}")
        _check_finite(value, where)
        owner, _, name = where.rpartition(".")
        bounds = STATISTICS_RANGES.get(owner.rpartition(".")[2], {}).get(name)
        if bounds is not None:
            low, high = bounds
            if not bool(((value >= low) & (value <= high)).all()):
                raise RunFileError(f"{where} holds values outside [{low:g}, {high:g}], which no run's statistics make")
    elif isinstance(reference, Mapping):
        if not isinstance(value, Mapping):
            raise RunFileError(f"{where} is {kind_of(value)}, not a dict")
        if set(reference) == {"state", "param_groups"}:
            optimizer = optimizers.get(where.rsplit(".", 1)[-1])
            _check_optimizer(value, reference, where, optimizer)
            return
        missing, extra = [k for k in reference if k not in value], [k for k in value if k not in reference]
        if missing or extra:
            raise RunFileError(f"{where} lacks {missing[0]}" if missing else
                               f"{where} holds {shown(extra[0])}, which the config's learner has not")
        for key, part in reference.items():
            _check_like(value[key], part, f"{where}.{key}", optimizers)
    elif isinstance(reference, (list, tuple)):
        if not isinstance(value, (list, tuple)) or len(value) != len(reference):
            raise RunFileError(f"{where} is {shown(value)}, not {len(reference)} items")
        for i, (item, part) in enumerate(zip(value, reference)):
            _check_like(item, part, f"{where}[{i}]", optimizers)
    elif isinstance(reference, bool):
        if not isinstance(value, bool):
            raise RunFileError(f"{where} is {shown(value)}, not true or false")
    elif isinstance(reference, int):
        if not isinstance(value, int) or isinstance(value, bool) or value < 0:
            raise RunFileError(f"{where} is {shown(value)}, not a count")
    elif isinstance(reference, float):
        if not is_number(value):
            raise RunFileError(f"{where} is {shown(value)}, not a finite number")
    elif isinstance(reference, str):
        if not isinstance(value, str):
            raise RunFileError(f"{where} is {shown(value)}, not a string")
    elif value is not None and reference is None:
        raise RunFileError(f"{where} is {shown(value)}, where the config's learner has nothing")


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
            if is_number(ref_value) or isinstance(ref_value, tuple):  # lr, eps, betas: what each step uses
                if key not in group:
                    raise RunFileError(f"{where}.param_groups[{i}] lacks {key}")
                numbers = group[key] if isinstance(ref_value, tuple) else (group[key],)
                most = 1.0 if key in ("lr", "betas") else math.inf  # as the config's learning rates are bounded
                if not isinstance(numbers, (list, tuple)) or not all(is_number(n) and 0 <= n <= most
                                                                     for n in numbers):
                    raise RunFileError(f"{where}.param_groups[{i}].{key} is {shown(group[key])}, not a finite "
                                       f"number >= 0{'' if most == math.inf else f' and <= {most:g}'}")
    shapes = None if optimizer is None else [p.shape for g in optimizer.param_groups for p in g["params"]]
    indices = {index for group in reference["param_groups"] for index in group["params"]}
    for index, state in states.items():
        if index not in indices or not isinstance(state, Mapping):
            raise RunFileError(f"{where}.state holds {shown(index)}, which is not one of the config's parameters")
        for name, tensor in state.items():
            at = f"{where}.state[{index}].{name}"
            if not isinstance(tensor, torch.Tensor) or not tensor.is_floating_point():
                raise RunFileError(f"{at} is {kind_of(tensor)}, not a tensor of numbers")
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


def is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def is_count(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and 0 <= value <= MAX_COUNT


def kind_of(value) -> str:
    name = type(value).__name__
    return "None" if value is None else f"{'an' if name[0] in 'aeiou' else 'a'} {name}"


def shown(value) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _tensor(tensor: torch.Tensor) -> str:
    shape = "x".join(str(n) for n in tensor.shape) or "scalar"
    return f"{shape} {str(tensor.dtype).removeprefix('torch.')}"
