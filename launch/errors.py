"""The error a training run ends with when it cannot start or go on (a run directory that is taken,
a learner that died, an actor that finds no learner). It sits in a module of its own so that every
launch module, zenrl's API and the command line can raise and catch it without importing the rest.
"""


class TrainingError(RuntimeError):
    pass
