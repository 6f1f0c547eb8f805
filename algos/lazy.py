"""``torch = lazy_import("torch")``: a module name that imports its module on first use.

Everything that reads the algorithm registry imports the algorithm modules, the command line's parser
included (each algorithm's flags come from its config), and importing torch takes seconds. So the
algorithm modules and their helpers name torch with this instead of ``import torch``: ``torch.tensor``
and ``torch.no_grad()`` read as usual, and torch loads the first time code asks it for an attribute,
as building a network or running an update does. Until then ``"torch" not in sys.modules``.

At that first use the name is rebound, in the module that called ``lazy_import``, to the module itself,
so from then on it is a plain global lookup and monkeypatching the module works as it would with
``import torch``. A decorator or a default argument made from it at class definition would load it at
import (``@torch.no_grad()``): such code uses ``with torch.no_grad():`` inside the method instead, and
annotations take ``Tensor`` from an import under ``typing.TYPE_CHECKING``.
"""
from __future__ import annotations

import importlib
import sys
from types import ModuleType


class LazyModule:
    """Stands for module ``name`` in ``namespace`` (a module's globals) until an attribute is asked for."""

    def __init__(self, name: str, namespace: dict):
        object.__setattr__(self, "_name", name)
        object.__setattr__(self, "_namespace", namespace)

    def _load(self) -> ModuleType:
        module = importlib.import_module(self._name)
        for key, value in list(self._namespace.items()):
            if value is self:
                self._namespace[key] = module
        return module

    def __getattr__(self, attr: str):
        return getattr(self._load(), attr)

    def __setattr__(self, attr: str, value) -> None:
        setattr(self._load(), attr, value)

    def __repr__(self) -> str:
        return f"<module {self._name!r}, imported on first use>"


def lazy_import(name: str) -> LazyModule:
    """Module ``name`` (absolute: "torch", "torch.nn.functional"), imported when first used; assign it to a
    module-level name of the calling module."""
    return LazyModule(name, sys._getframe(1).f_globals)
