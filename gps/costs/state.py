"""A penalty on the distance of one named slice of the state from a target."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gps.costs import _checks
from gps.costs.base import CostExpansion
from gps.costs.penalty import PENALTIES, penalty_expansion, penalty_value
from gps.costs.ramps import RAMP_MODES, ramp_weights
from gps.samples import SampleBatch


@dataclass(frozen=True)
class StateCostConfig:
    """Configuration of ``StateCost``.

    Args:
        slice_name: the state slice penalised, e.g. ``"joint_pos"``.
        target: target values of that slice, in its units.
        weights: per-element weights >= 0 (same length as ``target``); None means ones.
        penalty: ``"l2_l1"`` or ``"log"`` (see ``gps.costs.penalty``).
        l1, l2: weights of the l1-like and quadratic terms, >= 0.
        alpha: smoothing constant of the l1-like term, > 0.
        ramp: time ramp, one of ``RAMP_MODES``.
        final_weight: multiplier on the last step's weight, >= 0.
    """

    slice_name: str
    target: tuple[float, ...]
    weights: tuple[float, ...] | None = None
    penalty: str = "l2_l1"
    l1: float = 0.0
    l2: float = 1.0
    alpha: float = 1e-2
    ramp: str = "constant"
    final_weight: float = 1.0

    def __post_init__(self) -> None:
        if not isinstance(self.slice_name, str) or not self.slice_name:
            raise ValueError(f"slice_name must be a non-empty string, got {self.slice_name!r}")
        object.__setattr__(self, "target", _checks.real_tuple("target", self.target))
        if self.weights is not None:
            object.__setattr__(self, "weights", _checks.real_tuple("weights", self.weights, nonnegative=True))
            if len(self.weights) != len(self.target):
                raise ValueError(f"weights has {len(self.weights)} entries but target has {len(self.target)}")
        _checks.choice("penalty", self.penalty, PENALTIES)
        _checks.choice("ramp", self.ramp, RAMP_MODES)
        object.__setattr__(self, "l1", _checks.real("l1", self.l1, minimum=0.0))
        object.__setattr__(self, "l2", _checks.real("l2", self.l2, minimum=0.0))
        object.__setattr__(self, "alpha", _checks.real("alpha", self.alpha, positive=True))
        object.__setattr__(self, "final_weight", _checks.real("final_weight", self.final_weight, minimum=0.0))


class StateCost:
    """ramp_t · penalty(x[slice] − target); derivatives on that slice of x only."""

    def __init__(self, config: StateCostConfig) -> None:
        if not isinstance(config, StateCostConfig):
            raise TypeError(f"StateCost needs a StateCostConfig, got {type(config).__name__}")
        self.config = config
        self._target = np.asarray(config.target)
        self._weights = np.ones_like(self._target) if config.weights is None else np.asarray(config.weights)

    def evaluate(self, samples: SampleBatch) -> CostExpansion:
        """Value and derivatives at every (n, t) of ``samples``."""
        c = self.config
        N, T, dX, dU = samples.N, samples.T, samples.dX, samples.dU
        sl = _checks.slice_size(samples.layout, c.slice_name, self._target.size, "target")
        d = samples.X[..., sl] - self._target
        value, grad, hess = penalty_expansion(c.penalty, d, self._weights, c.l1, c.l2, c.alpha)
        ramp = ramp_weights(c.ramp, T, c.final_weight)
        out = _checks.zero_expansion(N, T, dX, dU)
        out.l[:] = ramp * value
        out.lx[..., sl] = np.einsum("t,nti->nti", ramp, grad)
        out.lxx[..., sl, sl] = np.einsum("t,ntij->ntij", ramp, hess)
        return out

    def value(self, samples: SampleBatch) -> np.ndarray:
        """The value alone at every (n, t) of ``samples``, (N, T): ``evaluate(samples).l``."""
        c = self.config
        sl = _checks.slice_size(samples.layout, c.slice_name, self._target.size, "target")
        d = samples.X[..., sl] - self._target
        return ramp_weights(c.ramp, samples.T, c.final_weight) * penalty_value(
            c.penalty, d, self._weights, c.l1, c.l2, c.alpha)
