"""The time-varying linear-Gaussian controller p(u_t | x_t) = N(K_t x_t + k_t, Σ_t)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gps.checks import shapes
from gps.shapes import axis_size


@dataclass(frozen=True)
class LinearGaussianController:
    """A value: gains, offsets and covariances with consistent factors.

    Build with :meth:`from_covariance` so that ``chol`` and ``inv_cov`` match ``cov``.

    Args:
        K: feedback gains, (T, dU, dX).
        k: offsets, (T, dU).
        cov: action covariances Σ_t, (T, dU, dU).
        chol: lower Cholesky factors L_t with L_t L_tᵀ = Σ_t, (T, dU, dU).
        inv_cov: precisions Σ_t⁻¹, (T, dU, dU).
    """

    K: np.ndarray
    k: np.ndarray
    cov: np.ndarray
    chol: np.ndarray
    inv_cov: np.ndarray

    def __post_init__(self) -> None:
        T, dU, dX = self.K.shape
        shapes("controller", {"k": (self.k, (T, dU)), "cov": (self.cov, (T, dU, dU)), "chol": (self.chol, (T, dU, dU)),
                              "inv_cov": (self.inv_cov, (T, dU, dU))})

    @classmethod
    def from_covariance(cls, K: np.ndarray, k: np.ndarray, cov: np.ndarray) -> "LinearGaussianController":
        """Build a controller, computing the Cholesky factor and precision of ``cov``.

        Raises:
            np.linalg.LinAlgError: if some Σ_t is not positive definite.
        """
        K = np.ascontiguousarray(K, dtype=np.float64)
        k = np.ascontiguousarray(k, dtype=np.float64)
        cov = np.ascontiguousarray(0.5 * (cov + np.swapaxes(cov, -1, -2)), dtype=np.float64)
        chol = np.linalg.cholesky(cov)
        eye = np.broadcast_to(np.eye(cov.shape[-1]), cov.shape)
        inv_chol = np.linalg.solve(chol, eye)
        inv_cov = np.swapaxes(inv_chol, -1, -2) @ inv_chol
        return cls(K=K, k=k, cov=cov, chol=chol, inv_cov=inv_cov)

    T = axis_size("K", 0)
    dU = axis_size("K", 1)
    dX = axis_size("K", 2)

    def act(self, t: int, x: np.ndarray, noise: np.ndarray, observation: np.ndarray | None = None) -> np.ndarray:
        """The action at step t: K_t x + k_t + L_t ε.

        Args:
            t: time step.
            x: state, (dX,) or batched (B, dX).
            noise: standard-normal ε, (dU,) or (B, dU).
            observation: ignored (local controllers act on the full state).
        Returns:
            u, (dU,) or (B, dU).
        """
        return x @ self.K[t].T + self.k[t] + noise @ self.chol[t].T

    def to_arrays(self, prefix: str = "") -> dict[str, np.ndarray]:
        """Arrays for an ``.npz`` checkpoint."""
        return {f"{prefix}K": self.K, f"{prefix}k": self.k, f"{prefix}cov": self.cov}

    @classmethod
    def from_arrays(cls, arrays, prefix: str = "") -> "LinearGaussianController":
        return cls.from_covariance(arrays[f"{prefix}K"], arrays[f"{prefix}k"], arrays[f"{prefix}cov"])
