"""A soft bound on one named slice of the state: zero inside a box, quadratic beyond its margins.

Joint limits are the standard case. The simulator enforces them as constraints, which make the
dynamics piecewise: at the limit a torque into it moves nothing. A per-step linear model fitted
across that switch keeps predicting progress that the arm cannot make, the step size shrinks to its
floor, and the condition stalls against the limit. A cost that grows before the limit tells the
C-step about the constraint it cannot model, so the local controllers stay in the smooth region.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gps.checks import non_negative, not_empty, require
from gps.config import Config
from gps.costs import common
from gps.costs.base import CostExpansion
from gps.samples import SampleBatch


@dataclass(frozen=True)
class StateBoundsCostConfig(Config):
    """Configuration of ``StateBoundsCost``.

    Args:
        slice_name: the state slice bounded, e.g. ``"joint_pos"``.
        lower, upper: the bounds of each entry of that slice, in its units (lower < upper).
        margin: the penalty starts this far inside each bound (same units), ≥ 0.
        weight: w in l = 0.5 w Σ_i (max(0, lower_i + margin − x_i)² + max(0, x_i − upper_i + margin)²), ≥ 0.
    """

    slice_name: str
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    margin: float = 0.0
    weight: float = 1.0

    def __post_init__(self) -> None:
        super().__post_init__()
        not_empty("StateBoundsCostConfig.slice_name", self.slice_name)
        not_empty("StateBoundsCostConfig.lower", self.lower)
        require(len(self.lower) == len(self.upper),
                f"lower has {len(self.lower)} entries but upper has {len(self.upper)}")
        require(all(lo < hi for lo, hi in zip(self.lower, self.upper)),
                f"every lower bound must be below its upper bound, got {self.lower} and {self.upper}")
        non_negative("StateBoundsCostConfig.margin", self.margin)
        non_negative("StateBoundsCostConfig.weight", self.weight)


class StateBoundsCost:
    """0.5 w · (distance beyond the margins)², per entry of a state slice; derivatives on that slice only."""

    def __init__(self, config: StateBoundsCostConfig) -> None:
        if not isinstance(config, StateBoundsCostConfig):
            raise TypeError(f"StateBoundsCost needs a StateBoundsCostConfig, got {type(config).__name__}")
        self.config = config
        self._low = np.asarray(config.lower) + config.margin
        self._high = np.asarray(config.upper) - config.margin

    def evaluate(self, samples: SampleBatch) -> CostExpansion:
        """Value and derivatives at every (n, t) of ``samples``."""
        c = self.config
        sl, below, above = self._beyond(samples)
        excess = below + above  # signed distance beyond the margins, (N, T, d)
        out = common.zero_expansion(samples.N, samples.T, samples.dX, samples.dU)
        out.l[:] = 0.5 * c.weight * ((below ** 2) + (above ** 2)).sum(axis=-1)
        out.lx[..., sl] = c.weight * excess
        active = ((below < 0.0).astype(float) + (above > 0.0).astype(float)) * c.weight
        index = np.arange(sl.start, sl.stop)
        out.lxx[..., index, index] = active
        return out

    def value(self, samples: SampleBatch) -> np.ndarray:
        """The value alone at every (n, t) of ``samples``, (N, T): ``evaluate(samples).l``."""
        _, below, above = self._beyond(samples)
        return 0.5 * self.config.weight * ((below ** 2) + (above ** 2)).sum(axis=-1)

    def _beyond(self, samples: SampleBatch) -> tuple[slice, np.ndarray, np.ndarray]:
        """The bounded slice, and how far each entry lies below / above its margin (≤ 0 / ≥ 0), (N, T, d)."""
        sl = common.slice_size(samples.layout, self.config.slice_name, self._low.size, "lower")
        x = samples.X[..., sl]
        # Margins wider than half the box overlap; then both sides pull towards the middle.
        return sl, np.minimum(x - self._low, 0.0), np.maximum(x - self._high, 0.0)
