"""What the costs share: the checks of their penalty settings, a layout slice of the right size, zeros."""

from __future__ import annotations

import numpy as np

from gps.checks import non_negative, not_empty, one_of, positive, require
from gps.costs.base import CostExpansion
from gps.costs.penalty import PENALTIES
from gps.costs.ramps import RAMP_MODES
from gps.samples import StateLayout


def check_penalty_settings(config) -> None:
    """The checks of the penalty fields that :class:`StateCostConfig` and :class:`EndEffectorCostConfig`
    share: ``penalty`` and ``ramp`` known, ``l1``, ``l2`` and ``final_weight`` ≥ 0, ``alpha`` > 0."""
    name = type(config).__name__
    one_of(f"{name}.penalty", config.penalty, PENALTIES)
    one_of(f"{name}.ramp", config.ramp, RAMP_MODES)
    for field in ("l1", "l2", "final_weight"):
        non_negative(f"{name}.{field}", getattr(config, field))
    positive(f"{name}.alpha", config.alpha)


def non_negative_weights(where: str, weights: tuple[float, ...] | None) -> None:
    """A non-empty tuple of weights ≥ 0 (None passes: all ones)."""
    if weights is not None:
        not_empty(where, weights)
        require(min(weights) >= 0, f"{where} must be >= 0, got {weights!r}")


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
