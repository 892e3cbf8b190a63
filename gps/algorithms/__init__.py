"""Algorithms behind one iteration interface; an experiment picks one by name.

Every algorithm nests the local-controller layer (:mod:`gps.algorithms.local_controllers`) in its
config and state and adds only what is its own; adding one is a module whose class names its
``config_class``, plus a line in :data:`ALGORITHMS`.
"""

from __future__ import annotations

import importlib
from types import MappingProxyType
from typing import Any

from gps.errors import UserError

#: Algorithm name → ``"module:Class"``, imported only when asked for (the policy algorithms need torch).
ALGORITHMS = MappingProxyType({
    "traj_opt": "gps.algorithms.traj_opt:TrajOpt",
    "mdgps": "gps.algorithms.mdgps:MDGPS",
    "badmm": "gps.algorithms.badmm:BADMM",
    "pi2": "gps.algorithms.pi2:PI2",
    "pilqr": "gps.algorithms.pilqr:PILQR",
    "pilqr_mdgps": "gps.algorithms.pilqr_mdgps:PILQRMDGPS",
})


def algorithm_class(name: str) -> type:
    """The algorithm class registered as ``name``; an unknown name is a ``UserError``."""
    if name not in ALGORITHMS:
        raise UserError(f"unknown algorithm {name!r} (known: {', '.join(ALGORITHMS)})")
    module_name, class_name = ALGORITHMS[name].split(":")
    return getattr(importlib.import_module(module_name), class_name)


def algorithm_classes() -> dict[str, tuple[type, type]]:
    """Name → (config class, algorithm class) of every registered algorithm."""
    classes = {name: algorithm_class(name) for name in ALGORITHMS}
    return {name: (cls.config_class, cls) for name, cls in classes.items()}


def build_algorithm(name: str, config: Any, task: Any):
    """Construct the named algorithm for ``task``; the config must be of that algorithm's type."""
    cls = algorithm_class(name)
    if not isinstance(config, cls.config_class):
        raise UserError(f"algorithm {name!r} needs a {cls.config_class.__name__}, got {type(config).__name__}")
    return cls(config, task)
