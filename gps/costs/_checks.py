"""Validation helpers shared by the cost configurations."""

from __future__ import annotations

import math
from numbers import Real

import numpy as np

from gps.costs.base import CostExpansion
from gps.samples import StateLayout


def real(name: str, value: object, *, minimum: float | None = None, positive: bool = False) -> float:
    """``value`` as a finite float; ValueError naming ``name`` otherwise.

    Args:
        name: the configuration field, for the error message.
        value: what the user passed.
        minimum: smallest allowed value (inclusive), or None.
        positive: require value > 0.
    """
    if isinstance(value, bool) or not isinstance(value, Real) or not math.isfinite(float(value)):
        raise ValueError(f"{name} must be a finite real number, got {value!r}")
    value = float(value)
    if minimum is not None and value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    if positive and value <= 0.0:
        raise ValueError(f"{name} must be > 0, got {value}")
    return value


def real_tuple(name: str, value: object, *, nonnegative: bool = False) -> tuple[float, ...]:
    """``value`` as a non-empty tuple of finite floats; ValueError naming ``name`` otherwise."""
    if isinstance(value, (str, bytes)) or not isinstance(value, (tuple, list, np.ndarray)):
        raise ValueError(f"{name} must be a tuple of real numbers, got {value!r}")
    out = tuple(real(f"{name}[{i}]", v, minimum=0.0 if nonnegative else None) for i, v in enumerate(value))
    if not out:
        raise ValueError(f"{name} must not be empty")
    return out


def choice(name: str, value: object, options: tuple[str, ...]) -> str:
    """``value`` if it is one of ``options``; ValueError naming ``name`` and the options otherwise."""
    if value not in options:
        raise ValueError(f"{name} must be one of {list(options)}, got {value!r}")
    return value  # type: ignore[return-value]


def slice_size(layout: StateLayout, slice_name: str, expected: int, field: str) -> slice:
    """The layout's slice ``slice_name``, checking it has ``expected`` entries (to match ``field``)."""
    sl = layout[slice_name]
    size = sl.stop - sl.start
    if size != expected:
        raise ValueError(f"{field} has {expected} entries but state slice {slice_name!r} has {size}")
    return sl


def zero_expansion(N: int, T: int, dX: int, dU: int) -> CostExpansion:
    """A CostExpansion of zeros, to be filled in by a cost."""
    return CostExpansion(l=np.zeros((N, T)), lx=np.zeros((N, T, dX)), lu=np.zeros((N, T, dU)),
                         lxx=np.zeros((N, T, dX, dX)), luu=np.zeros((N, T, dU, dU)),
                         lux=np.zeros((N, T, dU, dX)))
