"""pybullet, imported on first use.

The simulator's modules also hold configs and helpers that training and evaluation need (``GenConfig``
checks ``data.generate`` before any work), so they import ``p`` from here instead of ``import pybullet as
p``. Training and evaluation on stored scene files then run where pybullet is not installed (a GPU image
without a package index, a cluster node); a simulation call there raises an ``ImportError`` that says so.
"""

from __future__ import annotations

import importlib
from types import ModuleType
from typing import Any


class _LazyModule(ModuleType):
    """Stands for ``pybullet``: the first attribute read imports it and copies its namespace in."""

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__"):
            raise AttributeError(name)
        try:
            module = importlib.import_module("pybullet")
        except ImportError as e:
            raise ImportError(
                "simulation (scene generation, clearing, gripper checks) needs pybullet: "
                "pip install 'pybullet>=3.2.7'. Training and evaluation on stored scene files do not."
            ) from e
        self.__dict__.update(module.__dict__)
        return getattr(module, name)


#: the pybullet module, imported when first used
p: Any = _LazyModule("pybullet")
