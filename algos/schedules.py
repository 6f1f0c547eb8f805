"""Learning-rate schedules that the configs and the updaters share; no torch, so a config may name one."""


def annealed(rate: float, done: float, budget: float) -> float:
    """``rate`` falling linearly to 0 over ``budget`` (--anneal-lr): rate x (1 - done / budget), and 0 past it."""
    return rate * max(0.0, 1.0 - done / budget)
