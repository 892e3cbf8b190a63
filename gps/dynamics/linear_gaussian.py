"""The model x_{t+1} ~ N(F_t [x_t; u_t] + f_t, Σ_t) with an initial-state Gaussian."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gps.checks import shapes
from gps.shapes import axis_size


@dataclass(frozen=True)
class LinearGaussianDynamics:
    """A value holding fitted time-varying linear-Gaussian dynamics.

    Entry t maps (x_t, u_t) to x_{t+1}; entry T-1 is unused and zero.

    Args:
        F: (T, dX, dX+dU).
        f: (T, dX).
        cov: transition noise Σ^dyn_t, (T, dX, dX).
        x0_mean: initial-state mean μ_0, (dX,).
        x0_cov: initial-state covariance Σ_0, (dX, dX).
    """

    F: np.ndarray
    f: np.ndarray
    cov: np.ndarray
    x0_mean: np.ndarray
    x0_cov: np.ndarray

    def __post_init__(self) -> None:
        T, dX, dXU = self.F.shape
        shapes("dynamics", {"f": (self.f, (T, dX)), "cov": (self.cov, (T, dX, dX)), "x0_mean": (self.x0_mean, (dX,)),
                            "x0_cov": (self.x0_cov, (dX, dX))})

    T = axis_size("F", 0)
    dX = axis_size("F", 1)

    @property
    def dU(self) -> int:
        return self.F.shape[2] - self.F.shape[1]

    def has_nan(self) -> bool:
        return not (np.isfinite(self.F).all() and np.isfinite(self.f).all() and np.isfinite(self.cov).all()
                    and np.isfinite(self.x0_mean).all() and np.isfinite(self.x0_cov).all())

    def to_arrays(self, prefix: str = "") -> dict[str, np.ndarray]:
        return {f"{prefix}F": self.F, f"{prefix}f": self.f, f"{prefix}cov": self.cov,
                f"{prefix}x0_mean": self.x0_mean, f"{prefix}x0_cov": self.x0_cov}

    @classmethod
    def from_arrays(cls, arrays, prefix: str = "") -> "LinearGaussianDynamics":
        return cls(F=np.asarray(arrays[f"{prefix}F"]), f=np.asarray(arrays[f"{prefix}f"]),
                   cov=np.asarray(arrays[f"{prefix}cov"]), x0_mean=np.asarray(arrays[f"{prefix}x0_mean"]),
                   x0_cov=np.asarray(arrays[f"{prefix}x0_cov"]))
