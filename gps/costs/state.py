"""A penalty on the distance of one named slice of the state from a target."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gps.checks import not_empty, require
from gps.config import Config
from gps.costs import common
from gps.costs.base import CostExpansion
from gps.costs.penalty import penalty_expansion, penalty_value
from gps.costs.ramps import ramp_weights
from gps.samples import SampleBatch


@dataclass(frozen=True)
class StateCostConfig(Config):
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
        super().__post_init__()
        not_empty("StateCostConfig.slice_name", self.slice_name)
        not_empty("StateCostConfig.target", self.target)
        common.non_negative_weights("StateCostConfig.weights", self.weights)
        require(self.weights is None or len(self.weights) == len(self.target),
                f"weights has {len(self.weights or ())} entries but target has {len(self.target)}")
        common.check_penalty_settings(self)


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
        sl = common.slice_size(samples.layout, c.slice_name, self._target.size, "target")
        d = samples.X[..., sl] - self._target
        value, grad, hess = penalty_expansion(c.penalty, d, self._weights, c.l1, c.l2, c.alpha)
        ramp = ramp_weights(c.ramp, T, c.final_weight)
        out = common.zero_expansion(N, T, dX, dU)
        out.l[:] = ramp * value
        out.lx[..., sl] = np.einsum("t,nti->nti", ramp, grad)
        out.lxx[..., sl, sl] = np.einsum("t,ntij->ntij", ramp, hess)
        return out

    def value(self, samples: SampleBatch) -> np.ndarray:
        """The value alone at every (n, t) of ``samples``, (N, T): ``evaluate(samples).l``."""
        c = self.config
        sl = common.slice_size(samples.layout, c.slice_name, self._target.size, "target")
        d = samples.X[..., sl] - self._target
        return ramp_weights(c.ramp, samples.T, c.final_weight) * penalty_value(
            c.penalty, d, self._weights, c.l1, c.l2, c.alpha)
