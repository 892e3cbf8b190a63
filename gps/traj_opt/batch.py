"""Stacked (batched over conditions) views of dynamics, costs and controllers.

Every array carries a leading batch axis B (conditions, or conditions × η
candidates), so that one numpy call serves all of them; the backward and
forward recursions loop only over time.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from gps.controllers.linear_gaussian import LinearGaussianController
from gps.costs.base import QuadraticCost
from gps.dynamics.linear_gaussian import LinearGaussianDynamics
from gps.traj_opt.errors import TrajOptError


@dataclass(frozen=True)
class DynamicsBatch:
    """Linear-Gaussian dynamics of B conditions.

    Args:
        F: (B, T, dX, dX+dU); entry T-1 unused.
        f: (B, T, dX).
        cov: transition noise, (B, T, dX, dX).
        x0_mean: (B, dX).
        x0_cov: (B, dX, dX).
    """

    F: np.ndarray
    f: np.ndarray
    cov: np.ndarray
    x0_mean: np.ndarray
    x0_cov: np.ndarray

    @classmethod
    def stack(cls, dynamics: Sequence[LinearGaussianDynamics]) -> "DynamicsBatch":
        """Stack per-condition dynamics, checking that they are finite.

        Raises:
            TrajOptError: naming the first condition whose dynamics contain NaN or inf
                (entry T-1, which is unused, is not checked).
        """
        F = np.stack([d.F for d in dynamics], dtype=np.float64)
        f = np.stack([d.f for d in dynamics], dtype=np.float64)
        cov = np.stack([d.cov for d in dynamics], dtype=np.float64)
        x0_mean = np.stack([d.x0_mean for d in dynamics], dtype=np.float64)
        x0_cov = np.stack([d.x0_cov for d in dynamics], dtype=np.float64)
        bad = ~(_finite_per_entry(F[:, :-1]) & _finite_per_entry(f[:, :-1]) & _finite_per_entry(cov[:, :-1])
                & _finite_per_entry(x0_mean) & _finite_per_entry(x0_cov))
        if bad.any():
            raise TrajOptError(f"the dynamics of condition {int(np.flatnonzero(bad)[0])} contain NaN or inf; "
                               "refit them (more samples, or a stronger dynamics prior) before trajectory "
                               "optimisation")
        # The unused entry T-1 is zeroed to keep garbage out of the recursions.
        F[:, -1] = 0.0
        f[:, -1] = 0.0
        cov[:, -1] = 0.0
        return cls(F=F, f=f, cov=cov, x0_mean=x0_mean, x0_cov=x0_cov)

    @property
    def dX(self) -> int:
        return self.F.shape[2]

    def take(self, index: np.ndarray) -> "DynamicsBatch":
        """The conditions at ``index`` (1-D integer array) along the batch axis."""
        return DynamicsBatch(self.F[index], self.f[index], self.cov[index], self.x0_mean[index], self.x0_cov[index])


@dataclass(frozen=True)
class CostBatch:
    """Quadratic costs 0.5 zᵀCz + cᵀz + const of B conditions, z = [x; u].

    Args:
        C: (B, T, dX+dU, dX+dU).
        c: (B, T, dX+dU).
        const: (B, T).
    """

    C: np.ndarray
    c: np.ndarray
    const: np.ndarray

    @classmethod
    def stack(cls, costs: Sequence[QuadraticCost]) -> "CostBatch":
        """Stack per-condition costs.

        Raises:
            TrajOptError: naming the first condition whose cost contains NaN or inf.
        """
        C = np.stack([q.C for q in costs], dtype=np.float64)
        c = np.stack([q.c for q in costs], dtype=np.float64)
        const = np.stack([q.const for q in costs], dtype=np.float64)
        bad = ~(_finite_per_entry(C) & _finite_per_entry(c) & _finite_per_entry(const))
        if bad.any():
            raise TrajOptError(f"the cost of condition {int(np.flatnonzero(bad)[0])} contains NaN or inf")
        return cls(C=C, c=c, const=const)


@dataclass(frozen=True)
class ControllerBatch:
    """Linear-Gaussian controllers u ~ N(K x + k, Σ) of B conditions.

    Args:
        K: (B, T, dU, dX).
        k: (B, T, dU).
        cov: Σ, (B, T, dU, dU).
        inv_cov: Σ⁻¹, (B, T, dU, dU).
        logdet_cov: log det Σ, (B, T).
    """

    K: np.ndarray
    k: np.ndarray
    cov: np.ndarray
    inv_cov: np.ndarray
    logdet_cov: np.ndarray

    @classmethod
    def stack(cls, controllers: Sequence[LinearGaussianController]) -> "ControllerBatch":
        """Stack per-condition controllers (their Cholesky factors give log det Σ)."""
        chol = np.stack([p.chol for p in controllers])
        return cls(K=np.stack([p.K for p in controllers]), k=np.stack([p.k for p in controllers]),
                   cov=np.stack([p.cov for p in controllers]),
                   inv_cov=np.stack([p.inv_cov for p in controllers]),
                   logdet_cov=2.0 * np.log(np.diagonal(chol, axis1=-2, axis2=-1)).sum(-1))

    def take(self, index) -> "ControllerBatch":
        """The controllers at ``index`` (1-D integer array) along the batch axis."""
        return ControllerBatch(self.K[index], self.k[index], self.cov[index], self.inv_cov[index],
                               self.logdet_cov[index])

    def to_controllers(self) -> list[LinearGaussianController]:
        """One :class:`LinearGaussianController` per batch entry.

        Built with ``from_covariance`` (not from the stored precision) so that a controller
        is bit-identical to one reloaded from a checkpoint, which keeps resumed runs exact.
        """
        return [LinearGaussianController.from_covariance(self.K[b], self.k[b], self.cov[b])
                for b in range(self.K.shape[0])]


def _finite_per_entry(array: np.ndarray) -> np.ndarray:
    """(B,) bool: whether each batch entry of ``array`` is all finite.

    A sum is finite iff its terms are, unless it overflows; only then is the
    element-wise test (a full boolean temporary) run.
    """
    sums = array.reshape(array.shape[0], -1).sum(axis=1)
    finite = np.isfinite(sums)
    if not finite.all():
        finite = np.isfinite(array).reshape(array.shape[0], -1).all(axis=1)
    return finite
