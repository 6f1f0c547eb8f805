"""The error a training run ends with when it cannot start or go on (a run directory that is taken,
a learner that died, an actor that finds no learner). It sits in a module of its own so that every
launch module, zenrl's API and the command line can raise and catch it without importing the rest.
"""


class TrainingError(RuntimeError):
    pass


# A learner process's exit code once it has said, in its one line, which run files it could not write
# and what a resume would do: its supervisor adds no line of its own
FILES_NOT_WRITTEN = 3


def already_said(exc: BaseException) -> bool:
    """Whether ``exc``'s line has been printed already (by a child process): the command exits 2 quietly."""
    return getattr(exc, "said", False)
