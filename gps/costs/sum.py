"""A weighted sum of costs."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gps.checks import not_empty
from gps.config import Config
from gps.costs.base import Cost, CostExpansion, cost_value
from gps.samples import SampleBatch


@dataclass(frozen=True)
class WeightedSumCost(Config):
    """Σ_k weight_k · cost_k, expansions summed term by term.

    Args:
        terms: non-empty ``((cost, weight), ...)``; each cost has ``evaluate``, each weight is finite.
    """

    terms: tuple[tuple[Cost, float], ...]

    def __post_init__(self) -> None:
        super().__post_init__()
        not_empty("WeightedSumCost.terms", self.terms)

    def evaluate(self, samples: SampleBatch) -> CostExpansion:
        """Value and derivatives at every (n, t) of ``samples``."""
        total = None
        for cost, weight in self.terms:  # a handful of terms, not samples or steps
            term = cost.evaluate(samples).scaled(weight)
            total = term if total is None else total + term
        return total

    def value(self, samples: SampleBatch) -> np.ndarray:
        """The value alone at every (n, t) of ``samples``, (N, T): ``evaluate(samples).l``, summed in the
        same order (a term without ``value`` is evaluated in full, see :func:`gps.costs.base.cost_value`)."""
        total = None
        for cost, weight in self.terms:
            term = weight * cost_value(cost, samples)
            total = term if total is None else total + term
        return total
