"""Algorithms behind one iteration interface; an experiment picks one by name."""

from __future__ import annotations

from typing import Any

from gps.errors import UserError


def algorithm_classes() -> dict[str, tuple[type, type]]:
    """Name → (config class, algorithm class)."""
    from gps.algorithms.badmm import BADMM, BADMMConfig
    from gps.algorithms.mdgps import MDGPS, MDGPSConfig
    from gps.algorithms.traj_opt import TrajOpt, TrajOptConfig

    return {"traj_opt": (TrajOptConfig, TrajOpt), "mdgps": (MDGPSConfig, MDGPS), "badmm": (BADMMConfig, BADMM)}


def build_algorithm(name: str, config: Any, task: Any):
    """Construct the named algorithm for ``task``; the config must be of that algorithm's type."""
    classes = algorithm_classes()
    if name not in classes:
        raise UserError(f"unknown algorithm {name!r} (known: {', '.join(classes)})")
    config_class, algorithm_class = classes[name]
    if not isinstance(config, config_class):
        raise UserError(f"algorithm {name!r} needs a {config_class.__name__}, got {type(config).__name__}")
    return algorithm_class(config, task)
