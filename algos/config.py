"""Run configuration: one dataclass whose fields carry their own help, default and check.

Every field becomes a ``zenrl train`` flag (``envs_per_actor`` -> ``--envs-per-actor``),
is stored in ``config.json`` and is validated before any process starts. An
algorithm subclasses ``TrainConfig`` once, to add its own hyperparameters and to
set the defaults that suit it.
"""
from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from zenrl.protocol.codec import MAX_ACTORS, ConfigLimits

from .env_kwargs import MOST_CHARS as ENV_KWARGS_CHARS
from .env_kwargs import env_kwargs_text, parse_env_kwargs


class ConfigError(ValueError):
    """A setting that makes no sense; the message names the flag."""


def positive(x) -> bool:
    return x > 0


def non_negative(x) -> bool:
    return x >= 0


def discount(x) -> bool:
    return 0 < x <= 1


def probability(x) -> bool:
    return 0 <= x <= 1


def open_unit(x) -> bool:
    return 0 < x < 1


def learning_rate(x) -> bool:
    """Adam moves each weight by up to about the rate per step: above 1 a few steps overflow the weights."""
    return 0 < x <= 1


def count_or_auto(x) -> bool:
    return x >= -1


# Actors seed their generators with seed * 100,003 plus offsets that reach about 10^18 over a long run
# (actors/actor.py: actor_seed, RESTART_SEED_STRIDE), and torch's generators take seeds below 2**64;
# 32 bits keep every derived seed inside that, and are what most RL tools accept.
MAX_SEED = 2**32 - 1


def seed_value(x) -> bool:
    return 0 <= x <= MAX_SEED


CHECK_TEXT = {positive: "> 0", non_negative: ">= 0", discount: "in (0, 1]", probability: "in [0, 1]",
              open_unit: "in (0, 1)", learning_rate: "in (0, 1]", count_or_auto: ">= 0, or -1",
              seed_value: f"in [0, {MAX_SEED}]"}


def option(default, help: str, check: Callable[[Any], bool] | None = None, choices: tuple | None = None,
           aliases: tuple[str, ...] = (), most: int | None = None, sizes: tuple[int, int] | None = None):
    """A config field: its default, the help text ``--help`` shows, and what a valid value is.
    ``aliases``: older names of the field, still taken as flags, settings and config.json keys.
    ``most`` and ``sizes`` bound what an actor builds from a config that comes from the network: an
    integer's largest value or a string's most characters, and (most items, largest item) of a
    comma-separated list of sizes."""
    return field(default=default, metadata={"help": help, "check": check, "choices": choices, "aliases": aliases,
                                            "most": most, "sizes": sizes})


def aliases_of(config_cls) -> dict[str, str]:
    """{older name: field name} for every field of ``config_cls`` that was renamed."""
    return {alias: f.name for f in dataclasses.fields(config_cls) for alias in f.metadata.get("aliases", ())}


def flag_name(field_name: str) -> str:
    return "--" + field_name.replace("_", "-")


def parse_hidden(text: str) -> tuple[int, ...]:
    try:
        sizes = tuple(int(s) for s in str(text).split(","))  # "64,,64" is a typo, not two layers
    except ValueError:
        raise ConfigError(f"--hidden {text!r}: give layer sizes as comma-separated integers, e.g. 64,64") from None
    if not sizes or min(sizes) < 1:
        raise ConfigError(f"--hidden {text!r}: need at least one layer, every size >= 1")
    return sizes


def _check_type(f: dataclasses.Field, value) -> None:
    """The field's type, as its default has it: a config from JSON (config.json, or a RunConfig from the
    network) may hold anything, and a check like ``x > 0`` on a string would raise TypeError."""
    kind = type(f.default)
    ok = (isinstance(value, bool) if kind is bool else
          isinstance(value, (int, float)) and not isinstance(value, bool) if kind is float else
          isinstance(value, int) and not isinstance(value, bool) if kind is int else isinstance(value, kind))
    if not ok:
        names = {bool: "true or false", int: "an integer", float: "a number", str: "a string"}
        shown = repr(value) if len(repr(value)) <= 40 else repr(value)[:37] + "..."
        raise ConfigError(f"{flag_name(f.name)} must be {names.get(kind, kind.__name__)}, got {shown}")


MAX_STEPS = 10**12  # at a million env steps a second, eleven days
# Every integer setting without a ``most`` of its own (counts of steps, updates, episodes, samples)
# stays at or below this, so that none overflows the 64 bits torch, NumPy and msgpack give it.
MAX_COUNT = MAX_STEPS


@dataclass
class TrainConfig:
    """Settings every algorithm shares. Subclasses change defaults and add their own."""

    algo: str = option("ppo", "algorithm to train", most=256)
    env_id: str = option("Acrobot-v1", "Gymnasium environment id (discrete actions); Acrobot-v1 uses zenrl's "
                                       "batched NumPy implementation", most=256)
    env_kwargs: str = option("{}", "keyword arguments for gymnasium.make, a JSON object: an env's own parameters, "
                                   "or its time limit ('{\"max_episode_steps\": 1000}'), which zenrl's Acrobot-v1 "
                                   "takes (and nothing else); in Python a dict", most=ENV_KWARGS_CHARS)
    seed: int = option(0, "random seed for networks, actors' environments and evaluation", seed_value)
    steps: int = option(1_000_000, "budget of environment steps; training stops there if not earlier",
                        positive)
    mode: str = option("processes", "processes: learner and actors in their own processes over loopback TCP; "
                                    "inprocess: all in this process on one Zenoh session",
                       choices=("processes", "inprocess"))
    actors: int = option(1, "number of actor processes (or actor loops in inprocess mode)", positive,
                         most=MAX_ACTORS)
    envs_per_actor: int = option(32, "environments each actor steps in one batch", positive, most=4096)
    chunk_steps: int = option(32, "steps per environment in one trajectory chunk", positive, most=4096)
    gamma: float = option(0.99, "discount factor", discount)
    normalize_obs: bool = option(True, "standardise observations by their running mean and std (statistics "
                                       "kept in the networks and broadcast with the weights)")
    hidden: str = option("64,64", "hidden layer sizes of every network, comma-separated (count = layers)",
                         most=256, sizes=(8, 2048))
    max_policy_lag: int = option(4, "on-policy data acted by weights older than this many versions is dropped",
                                 non_negative)
    lead_chunks: int = option(-1, "backpressure window: chunks an actor may publish beyond its share of one "
                                  "update that the learner has not consumed yet. -1: one more share, so the "
                                  "actors collect the next batch while the learner learns from this one (a "
                                  "policy lag of one update, which the algorithms correct); 0: they wait",
                              count_or_auto, most=4096)
    stop_when_solved: bool = option(False, "stop once the mean of the last 100 training episodes reaches the "
                                           "environment's reward threshold")
    eval_every: int = option(0, "every this many env steps, evaluate the greedy policy during training (a kind=eval "
                                "row of metrics.csv, drawn on the learning curve; 0: never)", non_negative)
    eval_every_episodes: int = option(10, "greedy episodes of each --eval-every evaluation", positive)
    eval_episodes: int = option(100, "greedy evaluation episodes at the end, seeded apart from training",
                                non_negative)
    checkpoint_every: float = option(30.0, "seconds between checkpoints (RUN_DIR/checkpoint.pt, written atomically; "
                                           "one is always written at the end; 0: only then)", non_negative)
    visited_sample: int = option(20_000, "observations kept in RUN_DIR/visited.npz, a uniform sample of all the "
                                         "actors visited (for the figures)", non_negative)
    run_dir: str = option("", "where config.json, metrics.csv, checkpoint.pt and summary.json go: a new or empty "
                              "directory (default runs/<algo>-seed<seed>-<time>-<id>)")
    run_id: str = option("", "names the run in the Zenoh key space (default: a fresh id)")
    listen: str = option("", "learner's Zenoh endpoint in processes mode (default tcp/127.0.0.1 on a free port)")
    zenoh_config: str = option("", "a Zenoh JSON5 config file every role starts from (TLS, auth, ...)")
    torch_threads: int = option(1, "torch threads per process", positive, most=256)
    progress_every: float = option(1.0, "seconds between progress lines (0 turns them off)", non_negative)
    tensorboard: str = option("", "a directory for TensorBoard: every learner and actor metric, live, as scalars "
                                  "against env steps, into <this directory>/<the run directory's name> (needs pip "
                                  "install 'zenrl[tensorboard]')")

    def __post_init__(self) -> None:
        if isinstance(self.hidden, (tuple, list)):  # PPOConfig(hidden=(128, 128)) means "128,128"
            self.hidden = ",".join(str(size) for size in self.hidden)
        if isinstance(self.env_kwargs, dict):  # PPOConfig(env_kwargs={...}): its JSON text
            try:
                self.env_kwargs = env_kwargs_text(self.env_kwargs)
            except ValueError as exc:
                raise ConfigError(str(exc)) from None

    @property
    def hidden_sizes(self) -> tuple[int, ...]:
        return parse_hidden(self.hidden)

    @property
    def env_kwargs_dict(self) -> dict:
        """``env_kwargs`` as the keyword arguments of ``gymnasium.make``, checked (algos/env_kwargs.py)."""
        try:
            return parse_env_kwargs(self.env_kwargs, self.env_id)
        except ValueError as exc:
            raise ConfigError(str(exc)) from None

    def validate(self) -> "TrainConfig":
        """Raise ConfigError naming the first flag whose value makes no sense."""
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            check, choices = f.metadata.get("check"), f.metadata.get("choices")
            _check_type(f, value)
            if isinstance(value, float) and not math.isfinite(value):
                raise ConfigError(f"{flag_name(f.name)} must be a finite number, got {value}")
            if check is not None and not check(value):
                raise ConfigError(f"{flag_name(f.name)} must be {CHECK_TEXT.get(check, 'valid')}, got {value}")
            if choices is not None and value not in choices:
                raise ConfigError(f"{flag_name(f.name)} must be one of {', '.join(choices)}, got {value!r}")
        parse_hidden(self.hidden)  # raises ConfigError when malformed
        _ = self.env_kwargs_dict  # raises ConfigError when malformed, or not for this env
        if self.steps > MAX_STEPS:
            raise ConfigError(f"--steps {self.steps} is beyond {MAX_STEPS:.0e}, which no run here could take")
        self._check_bounds()
        self.check()
        return self

    def _check_bounds(self) -> None:
        """Every integer and string within what an actor accepts (``actor_limits``: TrainConfig's own
        ``most``, ``sizes`` and chunk cells, which an algorithm's redefinition of a field keeps), and
        every other integer at most MAX_COUNT."""
        limits = actor_limits()
        for f in dataclasses.fields(self):
            value, flag = getattr(self, f.name), flag_name(f.name)
            most = f.metadata.get("most") or limits.ints.get(f.name) or limits.chars.get(f.name)
            if isinstance(value, str):
                if most is not None and len(value) > most:
                    raise ConfigError(f"{flag} is {len(value)} characters long, more than an actor accepts "
                                      f"(at most {most})")
            elif isinstance(value, int) and not isinstance(value, bool):
                if most is not None and value > most:
                    raise ConfigError(f"{flag} {value} is more than an actor accepts (at most {most})")
                if most is None and value > MAX_COUNT:
                    raise ConfigError(f"{flag} {value} is beyond {MAX_COUNT:.0e}, which no run here could use")
        for name, (most_items, largest) in limits.sizes.items():
            sizes = parse_hidden(getattr(self, name))
            if len(sizes) > most_items or max(sizes, default=0) > largest:
                raise ConfigError(f"{flag_name(name)} {getattr(self, name)} is more than an actor accepts (at most "
                                  f"{most_items} layers of at most {largest})")
        (first, second), most_cells = limits.cells
        cells = getattr(self, first) * getattr(self, second)
        if cells > most_cells:
            raise ConfigError(f"{flag_name(first)} {getattr(self, first)} x {flag_name(second)} "
                              f"{getattr(self, second)} = {cells} env steps per chunk, more than an actor accepts "
                              f"(at most {most_cells})")

    def memory_needs(self, env, actors_here: bool = True) -> list[tuple[str, int]]:
        """The largest things a run of this config holds in memory, as (the settings that size it, bytes),
        for ``env`` (an EnvInfo): the learner's, and its actors' as well when ``actors_here``. Estimates
        that err on the large side, to refuse a setting that cannot fit before anything is allocated."""
        obs_bytes, width = FLOAT_BYTES * env.obs_dim, sum(self.hidden_sizes)
        sizes = (env.obs_dim, *self.hidden_sizes)
        policy = mlp_parameters((*sizes, env.num_actions))
        params = policy + mlp_parameters((*sizes, 1))  # and a critic, or DQN's target network
        actors = self.actors if actors_here else 0
        chunk = self.chunk_steps * self.envs_per_actor * (obs_bytes + STEP_BYTES)
        needs = [
            (f"--hidden {self.hidden}", FLOAT_BYTES * (params * NETWORK_COPIES + policy * actors)),
            # the sample, and while it is saved, its slice and the file's bytes
            (f"--visited-sample {self.visited_sample}", 3 * self.visited_sample * (obs_bytes + 8)),
            (f"--envs-per-actor {self.envs_per_actor} with --chunk-steps {self.chunk_steps} and --actors "
             f"{self.actors}", self.actors * CHUNKS_IN_FLIGHT * chunk * (2 if actors_here else 1)
             + actors * self.envs_per_actor * ENV_BYTES),
        ]
        evaluated = ENV_BYTES + 2 * obs_bytes + 2 * FLOAT_BYTES * width  # each episode has an env of its own
        for name in ("eval_episodes", "eval_every_episodes"):
            needs.append((f"{flag_name(name)} {getattr(self, name)}", getattr(self, name) * evaluated))
        per_sample = 2 * obs_bytes + STEP_BYTES + ACTIVATION_FLOATS * FLOAT_BYTES * width  # in a gradient step
        for name, each in (("replay_size", 2 * obs_bytes + STEP_BYTES), ("batch_size", per_sample),
                           ("batch_steps", per_sample), ("minibatch_size", per_sample),
                           ("episodes_per_update", per_sample * self.actors * (env.max_episode_steps or
                                                                                UNLIMITED_EPISODE_STEPS))):
            if hasattr(self, name):
                count = getattr(self, name)
                if name == "batch_steps":  # rounded up to whole chunks, an equal share from every actor
                    chunks = -(-count // (self.chunk_steps * self.envs_per_actor))
                    count = -(-chunks // self.actors) * self.actors * self.chunk_steps * self.envs_per_actor
                needs.append((f"{flag_name(name)} {getattr(self, name)}", count * each))
        return needs

    def check_memory(self, env, actors_here: bool = True) -> None:
        """ConfigError naming the setting, when what a run of this config holds (``memory_needs``) passes
        USABLE_FRACTION of this machine's memory (nothing is refused where the system does not say)."""
        machine = machine_memory()
        if machine is None:
            return
        usable = int(machine * USABLE_FRACTION)
        needs = self.memory_needs(env, actors_here)
        total = sum(size for _, size in needs)
        if total <= usable:
            return
        setting, size = max(needs, key=lambda need: need[1])
        whole = "" if size > usable else f" and the run as a whole {human_bytes(total)}"
        raise ConfigError(f"{setting} would take {human_bytes(size)} of memory{whole}; a run may take at most "
                          f"{human_bytes(usable)} here, {USABLE_FRACTION:.0%} of this machine's {human_bytes(machine)}")

    def check(self) -> None:
        """Cross-field checks an algorithm adds; called by validate()."""

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


# chunk_steps x envs_per_actor, an actor's chunk buffers: below ~100 MB
MOST_CHUNK_CELLS = (("chunk_steps", "envs_per_actor"), 1 << 20)

# What ``memory_needs`` counts, in bytes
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


def actor_limits() -> ConfigLimits:
    """The most an actor builds from a config that arrives from the network, before it knows the
    algorithm: the ``most`` and ``sizes`` of TrainConfig's fields (the settings every actor uses), and
    the chunk's cells. An algorithm's own defaults stay far below them."""
    ints, chars, sizes = {}, {}, {}
    for f in dataclasses.fields(TrainConfig):
        if f.metadata["most"] is not None:
            (chars if isinstance(f.default, str) else ints)[f.name] = f.metadata["most"]
        if f.metadata["sizes"] is not None:
            sizes[f.name] = f.metadata["sizes"]
    return ConfigLimits(ints, chars, sizes, MOST_CHUNK_CELLS)
