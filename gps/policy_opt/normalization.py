"""Observation normalisation computed from data: o ↦ (o − mean) / std."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

#: Below this std a dimension counts as constant: it is only shifted (see :meth:`ObservationNormalization.from_data`).
CONSTANT_STD = 1e-6


@dataclass(frozen=True)
class ObservationNormalization:
    """Per-dimension shift and scale of the vector observation.

    Args:
        mean: (d,) float64.
        std: (d,) float64, every entry positive (see :meth:`from_data`).
    """

    mean: np.ndarray
    std: np.ndarray

    def __post_init__(self) -> None:
        mean = np.ascontiguousarray(self.mean, dtype=np.float64)
        std = np.ascontiguousarray(self.std, dtype=np.float64)
        if mean.ndim != 1 or std.shape != mean.shape:
            raise ValueError(f"normalisation mean and std must both be (d,), got {mean.shape} and {std.shape}")
        if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(std))):
            raise ValueError("normalisation mean and std must be finite")
        if np.any(std <= 0.0):
            raise ValueError(f"normalisation std must be positive; dims {np.flatnonzero(std <= 0).tolist()} are not")
        object.__setattr__(self, "mean", mean)
        object.__setattr__(self, "std", std)

    @property
    def dim(self) -> int:
        return self.mean.shape[0]

    @classmethod
    def identity(cls, dim: int) -> "ObservationNormalization":
        """Mean 0, std 1: no change."""
        return cls(np.zeros(dim), np.ones(dim))

    @classmethod
    def from_data(cls, obs: np.ndarray, min_std: float = CONSTANT_STD) -> "ObservationNormalization":
        """Mean and std of ``obs`` (num, d) per dimension.

        A dimension whose std is below ``min_std`` (a constant one, in practice)
        gets std 1, so that it is only shifted, never divided by ~zero.
        """
        obs = np.asarray(obs, dtype=np.float64)
        if obs.ndim != 2 or obs.shape[0] == 0:
            raise ValueError(f"obs must be (num, d) with num ≥ 1, got {obs.shape}")
        if not np.all(np.isfinite(obs)):
            raise ValueError("obs contains NaN or inf; cannot compute a normalisation")
        mean = obs.mean(axis=0)
        std = obs.std(axis=0)
        std = np.where(std < min_std, 1.0, std)
        return cls(mean, std)

    def apply(self, obs: np.ndarray) -> np.ndarray:
        """(…, d) → (…, d), normalised."""
        return (np.asarray(obs, dtype=np.float64) - self.mean) / self.std


class Normalize(nn.Module):
    """The torch side of :class:`ObservationNormalization`: float32 buffers, (B, d) → (B, d)."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.register_buffer("mean", torch.zeros(dim, dtype=torch.float32))
        self.register_buffer("std", torch.ones(dim, dtype=torch.float32))

    @torch.no_grad()
    def set(self, normalization: ObservationNormalization) -> None:
        """Copy ``normalization``'s arrays into the buffers (same dim required)."""
        if normalization.dim != self.mean.shape[0]:
            raise ValueError(f"normalisation has dim {normalization.dim}, the policy expects {self.mean.shape[0]}")
        self.mean.copy_(torch.from_numpy(normalization.mean))
        self.std.copy_(torch.from_numpy(normalization.std))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return (obs - self.mean) / self.std
