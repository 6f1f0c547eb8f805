"""REINFORCE's hyperparameters and their flags, each actor's share of a batch and of the credit window
(no torch: the command line's parser reads them)."""
from __future__ import annotations

from dataclasses import dataclass

from .config import TrainConfig, with_default
from .fields import learning_rate, non_negative, option, positive
from .memory import UNLIMITED_EPISODE_STEPS, sample_bytes, setting_need
from .schedules import ANNEAL_HELP
from .value_norm import VALUE_NORMS, check_value_norm, value_norm_help

# A batch takes the whole --episodes-per-update from each of up to this many actors, and this many
# actors' worth in all with more (episodes_share)
FULL_SHARE_ACTORS = 4

# The --value-norm choices of --baseline value's critic: not returns, which would scale the rewards of the
# Monte Carlo returns and the policy's signal too, and this updater learns them in discounted return
BASELINE_VALUE_NORMS = tuple(name for name in VALUE_NORMS if name != "returns")


def episodes_share(episodes_per_update: int, actors: int) -> int:
    """The episodes each actor gives a batch: all of ``episodes_per_update`` with up to FULL_SHARE_ACTORS
    actors; with more, as many as make FULL_SHARE_ACTORS actors' worth in all (rounded up). An update
    costs env steps in proportion to its episodes, so a whole share from each of many actors leaves few
    updates in the budget; and a batch much smaller than the episodes running at once (one in every env
    of every actor) has each episode's steps span many policy versions."""
    return min(episodes_per_update, -(-episodes_per_update * FULL_SHARE_ACTORS // actors))


@dataclass
class ReinforceConfig(TrainConfig):
    algo: str = with_default("algo", "reinforce")
    steps: int = option(1_000_000, "budget of environment steps", positive)
    envs_per_actor: int = with_default("envs_per_actor", 64)
    chunk_steps: int = with_default("chunk_steps", 32)
    episodes_per_update: int = option(32, "finished episodes of each actor in one policy-gradient update, with up "
                                          f"to {FULL_SHARE_ACTORS} actors; with more, each gives "
                                          f"ceil({FULL_SHARE_ACTORS} x this / --actors), so a batch stays "
                                          f"{FULL_SHARE_ACTORS} actors' worth: an update costs env steps in proportion "
                                          "to its episodes, so whole shares from many actors leave few updates "
                                          "in the budget, while a smaller batch spread over many actors' envs "
                                          "has each episode's steps span more policy versions. A batch waits "
                                          "until every one of --actors actors has its share, except that once "
                                          "one actor has two shares (the others gone, or less than half as fast) "
                                          "it takes a share from each actor that has one, and the rest wait for "
                                          "the next batch", positive)
    actor_lr: float = option(5e-3, "policy network learning rate (Adam)", learning_rate)
    critic_lr: float = option(3e-3, "baseline value network learning rate (Adam), with --baseline value",
                              learning_rate)
    anneal_lr: bool = option(True, ANNEAL_HELP)
    baseline: str = option("none", "none: plain REINFORCE; value: subtract a learned V(s), whose targets "
                                   "--value-norm keeps at their scale (PopArt by default)", choices=("none", "value"))
    value_norm: str = option("popart", "with --baseline value, " + value_norm_help(BASELINE_VALUE_NORMS) +
                             " (with none, the critic starts too far from the returns and training stayed at -500 "
                             "on two of seeds 0-4)", choices=BASELINE_VALUE_NORMS)
    normalize_returns: bool = option(True, "centre each return on the batch's mean return at the same step of "
                                           "the episode, then scale by the std (a critic-free baseline)",
                                     aliases=("normalise_returns",))
    step_baseline: str = option("leave_one_out", "with --normalize-returns and no critic, each step's baseline: "
                                                 "the mean return of the other episodes at that step "
                                                 "(leave_one_out, unbiased) or of all of them (mean, which "
                                                 "shrinks the gradient by 1 - 1/N)",
                                choices=("leave_one_out", "mean"))
    ent_coef: float = option(0.01, "entropy bonus weight", non_negative)
    max_grad_norm: float = option(1.0, "gradient-norm clip: of the policy's and the baseline's gradients together, "
                                       "or of each network's with --clip-apart", positive)
    clip_apart: bool = option(False, "with --baseline value, clip the policy's and the baseline's gradients to "
                                     "--max-grad-norm each, not their global norm")
    max_policy_lag: int = option(8, "episodes with steps acted by weights older than this many versions are "
                                    "dropped", non_negative)

    def check(self) -> None:
        check_value_norm(self.value_norm, self.gamma)

    def memory_needs(self, env, actors_here: bool = True) -> list[tuple[str, int]]:
        """Every run's, and the samples of a batch: whole episodes, each at most the env's time limit long,
        from every actor."""
        episode = self.actors * (env.max_episode_steps or UNLIMITED_EPISODE_STEPS)
        return [*super().memory_needs(env, actors_here),
                setting_need(self, "episodes_per_update", self.episodes_per_update, sample_bytes(self, env) * episode)]


# A lone actor's share of the credit window (protocol/credit.py; the window is the share plus --lead-chunks,
# by default another share): about what one actor of the defaults (four chunks of 64 x 32 steps) fills
# while the learner takes an update, so that it acts on through the update
STEPS_IN_FLIGHT = 8_192
# Smaller chunks get no more: a share counted in them would grow without bound (8,192 one-step chunks), and
# the learner's inbox holds 256 chunks in all
MOST_CHUNKS_IN_FLIGHT = 4


def chunks_in_flight(cfg: ReinforceConfig) -> int:
    """The credit window's share of one update, over all actors. An update's episodes fill no fixed number
    of chunks, so the share is set by what keeps actors acting through an update, not by the batch. A lone
    actor would idle through each one: it gets STEPS_IN_FLIGHT in whole chunks, 1 to MOST_CHUNKS_IN_FLIGHT.
    Several actors each get one chunk: they share the machine's cores with the learner, so they do not
    idle, and chunks further ahead would only be older data (docs/tuning.md)."""
    if cfg.actors > 1:
        return 1
    steps_per_chunk = cfg.chunk_steps * cfg.envs_per_actor
    return min(MOST_CHUNKS_IN_FLIGHT, -(-STEPS_IN_FLIGHT // steps_per_chunk))  # a ceiling: at least 1
