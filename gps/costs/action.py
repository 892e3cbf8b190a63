"""The torque (action) cost l = 0.5 Σ_i w_i u_i²."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gps.config import Config
from gps.costs import common
from gps.costs.base import CostExpansion
from gps.samples import SampleBatch


@dataclass(frozen=True)
class ActionCostConfig(Config):
    """Configuration of ``ActionCost``.

    Args:
        weights: per-action-dimension weights w_i >= 0, length dU (1/(N·m)² for torques).
    """

    weights: tuple[float, ...]

    def __post_init__(self) -> None:
        super().__post_init__()
        common.non_negative_weights("ActionCostConfig.weights", self.weights)


class ActionCost:
    """Quadratic penalty on the applied action: l = 0.5 Σ_i w_i u_i², luu = diag(w)."""

    def __init__(self, config: ActionCostConfig) -> None:
        if not isinstance(config, ActionCostConfig):
            raise TypeError(f"ActionCost needs an ActionCostConfig, got {type(config).__name__}")
        self.config = config
        self._weights = np.asarray(config.weights)

    def evaluate(self, samples: SampleBatch) -> CostExpansion:
        """Value and derivatives at every (n, t) of ``samples``."""
        N, T, dX, dU = samples.N, samples.T, samples.dX, samples.dU
        w = self._weights
        U = samples.U
        out = common.zero_expansion(N, T, dX, dU)
        out.l[:] = self.value(samples)
        out.lu[:] = w * U
        out.luu[:] = np.diag(w)
        return out

    def value(self, samples: SampleBatch) -> np.ndarray:
        """The value alone at every (n, t) of ``samples``, (N, T): ``evaluate(samples).l``."""
        if samples.dU != self._weights.size:
            raise ValueError(f"weights has {self._weights.size} entries but the samples have dU={samples.dU}")
        U = samples.U
        return 0.5 * np.einsum("i,nti,nti->nt", self._weights, U, U)
