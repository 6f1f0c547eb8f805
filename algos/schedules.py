"""Learning-rate schedules that the configs and the updaters share; no torch, so a config may name one."""

# --anneal-lr's help, for an algorithm whose updates anneal every learning rate over the budget's env steps
ANNEAL_HELP = ("the learning rates fall linearly from their flags' values to 0 over the budget: the update that "
               "follows t env steps of learning, of --steps T, takes rate x (1 - t / T)")


def annealed(rate: float, done: float, budget: float) -> float:
    """``rate`` falling linearly to 0 over ``budget`` (--anneal-lr): rate x (1 - done / budget), and 0 past it."""
    return rate * max(0.0, 1.0 - done / budget)
