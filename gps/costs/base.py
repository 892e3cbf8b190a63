"""The cost interface: a per-sample expansion and its sample-averaged quadratic form."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from gps.samples import SampleBatch


@dataclass(frozen=True)
class CostExpansion:
    """Value and derivatives of a cost at every sampled (x_t, u_t).

    Args:
        l: (N, T).
        lx: (N, T, dX).
        lu: (N, T, dU).
        lxx: (N, T, dX, dX).
        luu: (N, T, dU, dU).
        lux: (N, T, dU, dX).
    """

    l: np.ndarray
    lx: np.ndarray
    lu: np.ndarray
    lxx: np.ndarray
    luu: np.ndarray
    lux: np.ndarray

    def __add__(self, other: "CostExpansion") -> "CostExpansion":
        return CostExpansion(self.l + other.l, self.lx + other.lx, self.lu + other.lu,
                             self.lxx + other.lxx, self.luu + other.luu, self.lux + other.lux)

    def scaled(self, weight: float) -> "CostExpansion":
        return CostExpansion(weight * self.l, weight * self.lx, weight * self.lu,
                             weight * self.lxx, weight * self.luu, weight * self.lux)


@dataclass(frozen=True)
class QuadraticCost:
    """A time-varying quadratic cost 0.5 zᵀ C_t z + c_tᵀ z + const_t with z = [x; u].

    Args:
        C: (T, dX+dU, dX+dU), symmetric.
        c: (T, dX+dU).
        const: (T,).
    """

    C: np.ndarray
    c: np.ndarray
    const: np.ndarray

    @classmethod
    def from_expansion(cls, expansion: CostExpansion, X: np.ndarray, U: np.ndarray) -> "QuadraticCost":
        """Re-centre each sample's expansion at z = 0 and average over samples.

        Args:
            expansion: derivatives evaluated at the samples.
            X: (N, T, dX) and U: (N, T, dU), the points of the expansion.
        """
        e = expansion
        Z = np.concatenate([X, U], axis=-1)
        dX = X.shape[-1]
        top = np.concatenate([e.lxx, np.swapaxes(e.lux, -1, -2)], axis=-1)
        bottom = np.concatenate([e.lux, e.luu], axis=-1)
        C = np.concatenate([top, bottom], axis=-2)
        grad = np.concatenate([e.lx, e.lu], axis=-1)
        Cz = np.einsum("ntij,ntj->nti", C, Z)
        c = grad - Cz
        const = e.l - np.einsum("nti,nti->nt", grad, Z) + 0.5 * np.einsum("nti,nti->nt", Z, Cz)
        C_mean = C.mean(axis=0)
        C_mean = 0.5 * (C_mean + np.swapaxes(C_mean, -1, -2))
        del dX
        return cls(C=C_mean, c=c.mean(axis=0), const=const.mean(axis=0))


@runtime_checkable
class Cost(Protocol):
    """Anything that evaluates a cost and its expansion on a batch of samples.

    A cost may also have ``value(samples) -> (N, T)``, the ``l`` of ``evaluate`` without the
    derivatives (every cost of this package has one); :func:`cost_value` uses it when it is there.
    """

    def evaluate(self, samples: SampleBatch) -> CostExpansion:
        """Value and derivatives at every (n, t) of ``samples``."""
        ...


def cost_value(cost: Cost, samples: SampleBatch) -> np.ndarray:
    """The cost's value at every (n, t) of ``samples``, (N, T): ``cost.value`` if the cost has one,
    else ``cost.evaluate(samples).l``."""
    value = getattr(cost, "value", None)
    return value(samples) if callable(value) else cost.evaluate(samples).l
