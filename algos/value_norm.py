"""--value-norm, the scale a critic learns its targets on: the choices, their help text, and the check of a
choice against the discount (no torch: the configs of the algorithms with a critic read it, and
networks.ValueNet implements each choice)."""
from __future__ import annotations

from .fields import ConfigError

# What each choice of --value-norm does to the critic (networks.ValueNet)
VALUE_NORM_CHOICES = {
    "none": "learnt as they come, in discounted return (about -15 to -55 on Acrobot-v1, where the critic starts "
            "near 0)",
    "popart": "standardised by running statistics, with the output layer rescaled so that V(s) is unchanged by "
              "each update of them (PopArt, van Hasselt et al. 2016)",
    "scale": "learnt in units of a fixed 1 / (1 - gamma) (100 at gamma 0.99), the returns' bound with a reward of "
             "-1 a step; needs --gamma below 1",
    "returns": "learnt from rewards scaled by a running estimate of the discounted return's standard deviation "
               "and clipped to +-10 (SB3's VecNormalize with norm_reward), as are the policy's advantages",
}
VALUE_NORMS = tuple(VALUE_NORM_CHOICES)


def value_norm_help(choices: tuple[str, ...]) -> str:
    """--value-norm's help for an algorithm that takes ``choices``."""
    described = "; ".join(f"{name}: {VALUE_NORM_CHOICES[name]}" for name in choices)
    return f"the critic's targets: {described}; values are shown in discounted return with each"


VALUE_NORM_HELP = value_norm_help(VALUE_NORMS)


def check_value_norm(value_norm: str, gamma: float) -> None:
    """ConfigError when ``value_norm`` cannot learn at discount ``gamma``: ``scale``'s unit, 1 / (1 - gamma),
    has no value at gamma 1."""
    if value_norm == "scale" and gamma >= 1:
        raise ConfigError("--value-norm scale learns values in units of 1 / (1 - gamma): it needs --gamma "
                          f"below 1, got {gamma}")
