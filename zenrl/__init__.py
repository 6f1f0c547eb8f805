"""zenrl: a distributed actor-learner trainer for deep RL over Eclipse Zenoh."""
from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("zenrl")
except PackageNotFoundError:  # imported from a source tree that was never installed
    __version__ = "0+unknown"
