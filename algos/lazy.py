"""``torch = lazy_import("torch")``: a module name that imports its module on first use.

The learner's run files (learner/run_files.py, checkpoints.py, state_check.py) and Adam (algos/adam.py)
are read by the command line's commands, which need none of torch, and write checkpoints, which need it:
they name torch with this, and torch loads the first time code asks the name for an attribute. The
algorithms' own modules import torch plainly; their configs, which the parser reads, are in modules that
import none.
"""
from __future__ import annotations

import importlib
from types import ModuleType


class LazyModule:
    """Stands for module ``name``: each attribute asked of it, or set on it, is the module's."""

    def __init__(self, name: str):
        object.__setattr__(self, "_name", name)

    def _load(self) -> ModuleType:
        return importlib.import_module(self._name)

    def __getattr__(self, attr: str):
        return getattr(self._load(), attr)

    def __setattr__(self, attr: str, value) -> None:
        setattr(self._load(), attr, value)

    def __repr__(self) -> str:
        return f"<module {self._name!r}, imported on first use>"


def lazy_import(name: str) -> LazyModule:
    """Module ``name`` (absolute: "torch", "torch.nn.functional"), imported when first used."""
    return LazyModule(name)
