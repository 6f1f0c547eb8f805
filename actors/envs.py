"""Vector environments for actors and evaluation, the facts about an env id a run needs, each env id's
record (``env_record``), and the registration of an env id that a run's fresh interpreters need to make it."""
from __future__ import annotations

import dataclasses
import importlib
import json
import os
from contextlib import contextmanager

import gymnasium as gym
import numpy as np
from gymnasium.envs.registration import EnvSpec
from gymnasium.vector import AutoresetMode

from zenrl.algos.algorithm import EnvInfo
from zenrl.algos.fields import ConfigError

from .acrobot_record import ACROBOT, ZENRL_ACROBOT
from .env_record import EnvRecord

# The environment variable that carries registrations (EnvSpec JSON, a list) to interpreters this process
# starts, which take its environment: an env id registered in a notebook is unknown to a fresh interpreter.
REGISTRATIONS_VAR = "ZENRL_ENV_REGISTRATIONS"
# Seeds of evaluation episodes live far from every training seed, so evaluation never replays training starts.
EVAL_SEED_OFFSET = 1_000_000_007
# The periodic evaluations that choose a run's best policy play seeds of their own, this far above the final
# evaluation's, so that the episodes that report on the chosen policy are not those it was chosen on
SELECTION_SEED_SHIFT = 500_000_000
SOLVE_WINDOW = 100  # an env is solved when the mean return of this many consecutive episodes reaches its threshold
# An unbounded observation dimension (CartPole's velocities) still holds nothing this large from a real
# env; a 1e30 would overflow the normalizer's float32 variance.
UNBOUNDED_OBS_LIMIT = 1e6
RECORDS: dict[str, EnvRecord] = {record.env_id: record for record in (ACROBOT, ZENRL_ACROBOT)}


def register_env_record(record: EnvRecord) -> None:
    """Make ``record`` the one ``env_record(record.env_id)`` returns, in this process."""
    RECORDS[record.env_id] = record


def env_record(env_id: str) -> EnvRecord:
    """``env_id``'s record: its own where one is registered, else the one of any Gymnasium env."""
    return RECORDS.get(env_id) or EnvRecord(env_id)


def env_info(env_id: str, env_kwargs: dict | None = None) -> EnvInfo:
    """The spaces, solve threshold, time limit and observation bounds (infinite ones replaced by
    UNBOUNDED_OBS_LIMIT) of ``env_id`` made with ``env_kwargs`` (checked ones: ``TrainConfig.env_kwargs_dict``);
    refuses what zenrl cannot train on, and keyword arguments the env does not take."""
    env_kwargs = env_kwargs or {}
    try:
        spec = gym.spec(env_id)
    except gym.error.Error as exc:
        raise ValueError(f"--env-id {env_id!r}: {exc}") from None
    try:
        env = gym.make(env_id, **env_kwargs)
    except gym.error.DependencyNotInstalled as exc:  # LunarLander without Box2D: the message says what to install
        raise ValueError(f"--env-id {env_id!r}: {exc}") from None
    except (TypeError, ValueError, gym.error.Error) as exc:  # a keyword the env does not take, or a bad value
        raise ValueError(f"--env-kwargs: {env_id} cannot be made with {json.dumps(env_kwargs)[:120]} "
                         f"({' '.join(str(exc).split())[:160]})") from None
    try:
        obs_space, act_space = env.observation_space, env.action_space
        declared = env_record(env_id).reward_range or getattr(env.unwrapped, "reward_range", None)
    finally:
        env.close()
    if not isinstance(act_space, gym.spaces.Discrete):
        raise ValueError(f"--env-id {env_id!r}: zenrl needs discrete actions, this env has {act_space}")
    if not isinstance(obs_space, gym.spaces.Box) or len(obs_space.shape) != 1:
        raise ValueError(f"--env-id {env_id!r}: zenrl needs flat Box observations, this env has {obs_space}")
    low = np.maximum(np.asarray(obs_space.low, np.float64), -UNBOUNDED_OBS_LIMIT)
    high = np.minimum(np.asarray(obs_space.high, np.float64), UNBOUNDED_OBS_LIMIT)
    return EnvInfo(int(obs_space.shape[0]), int(act_space.n), spec.reward_threshold,
                   env_kwargs.get("max_episode_steps", spec.max_episode_steps), tuple(low.tolist()),
                   tuple(high.tolist()), _finite_range(declared))


def _finite_range(declared) -> tuple[float, float] | None:
    """A declared reward range as two finite floats, low <= high; None for anything else (Gymnasium's
    old default of (-inf, inf) says nothing)."""
    try:
        low, high = (float(bound) for bound in declared)
    except (TypeError, ValueError):
        return None
    return (low, high) if np.isfinite([low, high]).all() and low <= high else None


def return_bounds(info: EnvInfo) -> tuple[float, float] | None:
    """The lowest and highest return an episode of the env can have: its one step's reward range over
    episodes of 1 to ``max_episode_steps`` steps (Acrobot-v1: [-500, 0]); None where the env declares no
    reward range or time limit."""
    if info.step_rewards is None or info.max_episode_steps is None:
        return None
    low, high = info.step_rewards
    most = info.max_episode_steps
    return min(low, low * most), max(high, high * most)


def make_vector_env(env_id: str, num_envs: int, autoreset_mode=AutoresetMode.SAME_STEP,
                    env_kwargs: dict | None = None) -> gym.vector.VectorEnv:
    """``num_envs`` envs of ``env_id`` as its record makes them (Acrobot-v1: zenrl's batched NumPy
    implementation, which takes ``max_episode_steps`` of the ``env_kwargs``, and nothing else: TrainConfig
    refuses the rest; any other id: Gymnasium's SyncVectorEnv, each env made with ``env_kwargs``). Actors
    use same-step autoreset: the final observation of an ended episode is in ``info["final_obs"]``."""
    return env_record(env_id).make_vector_env(num_envs, autoreset_mode, env_kwargs)


def final_observations(info: dict, done: np.ndarray, obs_dim: int) -> np.ndarray:
    """(k, D) final observations of the envs where ``done`` (same-step autoreset)."""
    if not done.any():
        return np.zeros((0, obs_dim), dtype=np.float32)
    return np.stack([np.asarray(o, dtype=np.float32) for o in info["final_obs"][done]])


# --- env ids registered in this process, for the interpreters it starts ---------------------------

def portable_spec(env_id: str) -> str:
    """``env_id``'s registration as EnvSpec JSON that another interpreter can register and make the env
    from. An entry point given as a class or function that its module exports travels as its import
    path; ConfigError says what to do about one that cannot travel."""
    spec = gym.spec(env_id)
    replaced = {}
    for name in ("entry_point", "vector_entry_point"):
        entry = getattr(spec, name)
        if callable(entry):
            path = import_path(entry)
            if path is None:
                where = getattr(entry, "__module__", None) or "nowhere importable"
                raise ConfigError(
                    f"--env-id {env_id!r}: registered with {name}={getattr(entry, '__qualname__', entry)!r} from "
                    f"{where}, which a run's fresh interpreters cannot import: register it with {name}="
                    "'yourmodule:YourEnv', a string naming a module they can import, or train with mode='inprocess'")
            replaced[name] = path
    try:
        return dataclasses.replace(spec, **replaced).to_json()
    except (TypeError, ValueError) as exc:  # kwargs that JSON cannot carry
        raise ConfigError(f"--env-id {env_id!r}: its registration cannot be passed to a run's fresh interpreters "
                          f"({' '.join(str(exc).split())[:200]}): register it in a module they import, with "
                          "kwargs of plain values, or train with mode='inprocess'") from None


def import_path(obj) -> str | None:
    """``module:name`` under which a fresh interpreter imports ``obj``, or None when it cannot: defined
    in ``__main__`` (a notebook, a script), inside a function, or not its module's own attribute."""
    module, name = getattr(obj, "__module__", None), getattr(obj, "__qualname__", "")
    if not module or module in ("__main__", "__mp_main__") or not name.isidentifier():
        return None
    try:
        found = getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError):
        return None
    return f"{module}:{name}" if found is obj else None


@contextmanager
def registered_for_children(*env_ids: str):
    """While it lasts, an interpreter started from this process (``zenrl.launch.child``, a
    grid's pool worker) registers ``env_ids`` as this process has them, by ``register_passed_envs``.
    A registration that cannot travel is refused on entry, before anything starts."""
    specs = [portable_spec(env_id) for env_id in env_ids]
    with environment_variable(REGISTRATIONS_VAR, json.dumps(specs)):
        yield


@contextmanager
def environment_variable(name: str, value: str):
    """``name`` set to ``value`` in this process's environment (and so in the children it starts) while
    it lasts; then as it was, unset if it was. Other variables are left as they are."""
    before = os.environ.get(name)
    os.environ[name] = value
    try:
        yield
    finally:
        if before is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = before


def register_passed_envs() -> list[str]:
    """Register the env ids that the process that started this one passed on (``registered_for_children``)
    as that process has them; returns the ids this interpreter did not know so."""
    registered = []
    for text in json.loads(os.environ.get(REGISTRATIONS_VAR) or "[]"):
        spec = EnvSpec.from_json(text)
        if gym.registry.get(spec.id) != spec:
            gym.registry[spec.id] = spec
            registered.append(spec.id)
    return registered
