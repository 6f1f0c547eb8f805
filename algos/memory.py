"""What a run of a config holds in memory, estimated before anything is allocated, and the refusal of a
setting that cannot fit this machine. ``TrainConfig.memory_needs`` counts what every run holds
(``run_memory_needs``); an algorithm's config adds what its own settings size (replay, batches). No torch."""
from __future__ import annotations

import os
from pathlib import Path

from .fields import ConfigError, flag_name

# What the estimates count, in bytes
FLOAT_BYTES = 4
STEP_BYTES = 40  # an env step's action, reward, flags, log-probability, lag and advantage, beside its observation
ENV_BYTES = 16 << 10  # one environment of a vector env, generously: Gymnasium's env objects and generators
NETWORK_COPIES = 12  # the learner's networks, their gradients, Adam's two moments, a checkpoint's and a message's bytes
ACTIVATION_FLOATS = 8  # per sample and hidden unit in a gradient step: outputs and gradients of two networks
CHUNKS_IN_FLIGHT = 3  # per actor: the one it builds and its credit window, which the learner may hold
UNLIMITED_EPISODE_STEPS = 1000  # an env without a time limit: episodes counted at this length
USABLE_FRACTION = 0.5  # of the machine's memory, what one run may take: the rest is the system's and the interpreters'


def mlp_parameters(sizes: tuple[int, ...]) -> int:
    """Weights and biases of a fully connected network through ``sizes``."""
    return sum((a + 1) * b for a, b in zip(sizes[:-1], sizes[1:]))


def human_bytes(size: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if size < 1024 or unit == "PiB":
            return f"{size:.0f} {unit}" if unit == "B" else f"{size:.1f} {unit}"
        size /= 1024
    raise AssertionError("unreachable")


def machine_memory() -> int | None:
    """This machine's memory in bytes, or its cgroup's limit when that is lower (a container); None
    where the system does not say."""
    try:
        total = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, ValueError, OSError):  # no sysconf (Windows), or no such name
        return None
    for limit_file in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            text = Path(limit_file).read_text().strip()
        except OSError:
            continue
        if text.isdigit():
            total = min(total, int(text))
    return total if total > 0 else None


def transition_bytes(env) -> int:
    """One transition of ``env`` (an EnvInfo) as replay holds it: two observations and the step's numbers."""
    return 2 * FLOAT_BYTES * env.obs_dim + STEP_BYTES


def sample_bytes(cfg, env) -> int:
    """One sample of a gradient step: its transition, and the activations and gradients of its networks."""
    return transition_bytes(env) + ACTIVATION_FLOATS * FLOAT_BYTES * sum(cfg.hidden_sizes)


def setting_need(cfg, name: str, count: int, each: int) -> tuple[str, int]:
    """(the setting ``name`` of ``cfg`` as its flag and value, ``count`` things of ``each`` bytes)."""
    return f"{flag_name(name)} {getattr(cfg, name)}", count * each


def run_memory_needs(cfg, env, actors_here: bool) -> list[tuple[str, int]]:
    """What every run of ``cfg`` holds, as (the settings that size it, bytes), for ``env`` (an EnvInfo):
    the networks, the visited sample, the chunks and environments, and the evaluations' episodes."""
    obs_bytes, width = FLOAT_BYTES * env.obs_dim, sum(cfg.hidden_sizes)
    sizes = (env.obs_dim, *cfg.hidden_sizes)
    policy = mlp_parameters((*sizes, env.num_actions))
    params = policy + mlp_parameters((*sizes, 1))  # and a critic, or DQN's target network
    actors = cfg.actors if actors_here else 0
    chunk = cfg.chunk_steps * cfg.envs_per_actor * (obs_bytes + STEP_BYTES)
    needs = [
        (f"--hidden {cfg.hidden}", FLOAT_BYTES * (params * NETWORK_COPIES + policy * actors)),
        # the sample, and while it is saved, its slice and the file's bytes
        (f"--visited-sample {cfg.visited_sample}", 3 * cfg.visited_sample * (obs_bytes + 8)),
        (f"--envs-per-actor {cfg.envs_per_actor} with --chunk-steps {cfg.chunk_steps} and --actors "
         f"{cfg.actors}", cfg.actors * CHUNKS_IN_FLIGHT * chunk * (2 if actors_here else 1)
         + actors * cfg.envs_per_actor * ENV_BYTES),
    ]
    evaluated = ENV_BYTES + 2 * obs_bytes + 2 * FLOAT_BYTES * width  # each episode has an env of its own
    for name in ("eval_episodes", "eval_every_episodes"):
        needs.append(setting_need(cfg, name, getattr(cfg, name), evaluated))
    return needs


def check_fits(needs: list[tuple[str, int]]) -> None:
    """ConfigError naming the setting, when ``needs`` (a config's ``memory_needs``) pass USABLE_FRACTION of
    this machine's memory (nothing is refused where the system does not say)."""
    machine = machine_memory()
    if machine is None:
        return
    usable = int(machine * USABLE_FRACTION)
    total = sum(size for _, size in needs)
    if total <= usable:
        return
    setting, size = max(needs, key=lambda need: need[1])
    whole = "" if size > usable else f" and the run as a whole {human_bytes(total)}"
    raise ConfigError(f"{setting} would take {human_bytes(size)} of memory{whole}; a run may take at most "
                      f"{human_bytes(usable)} here, {USABLE_FRACTION:.0%} of this machine's {human_bytes(machine)}")
