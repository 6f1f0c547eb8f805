"""Run configuration: one dataclass whose fields carry their own help, default and check (``option``,
algos/fields.py), and the bounds an actor puts on a config that comes from the network.

Every field becomes a ``zenrl train`` flag (``envs_per_actor`` -> ``--envs-per-actor``),
is stored in ``config.json`` and is validated before any process starts. An
algorithm subclasses ``TrainConfig`` once, to add its own hyperparameters and to
set the defaults that suit it.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from zenrl.protocol.codec import MAX_ACTORS, ConfigLimits

from .env_kwargs import MOST_CHARS as ENV_KWARGS_CHARS
from .env_kwargs import env_kwargs_text, parse_env_kwargs
from .fields import (
    ConfigError,
    check_field,
    count_or_auto,
    discount,
    flag_name,
    non_negative,
    option,
    parse_hidden,
    positive,
    seed_value,
)
from .memory import check_fits, run_memory_needs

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
            check_field(f, getattr(self, f.name))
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
        that err on the large side, to refuse a setting that cannot fit before anything is allocated. An
        algorithm adds what its own settings size (algos/memory.py)."""
        return run_memory_needs(self, env, actors_here)

    def check_memory(self, env, actors_here: bool = True) -> None:
        """ConfigError naming the setting, when what a run of this config holds (``memory_needs``) passes
        what this machine lets one run take (``memory.check_fits``)."""
        check_fits(self.memory_needs(env, actors_here))

    def check(self) -> None:
        """Cross-field checks an algorithm adds; called by validate()."""

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def with_default(name: str, default):
    """TrainConfig's field ``name`` with another default, for an algorithm's config: its help, check and
    bounds as TrainConfig has them."""
    shared = next(f for f in dataclasses.fields(TrainConfig) if f.name == name)
    return dataclasses.field(default=default, metadata=shared.metadata)


# chunk_steps x envs_per_actor, an actor's chunk buffers: below ~100 MB
MOST_CHUNK_CELLS = (("chunk_steps", "envs_per_actor"), 1 << 20)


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
