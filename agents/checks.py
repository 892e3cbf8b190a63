"""The argument checks every agent's sampling shares (MuJoCo scenes and dm_control suite tasks)."""

from __future__ import annotations

import numpy as np


def check_condition(condition: int, n_conditions: int) -> None:
    """Raise IndexError unless 0 ≤ ``condition`` < ``n_conditions``."""
    if not 0 <= condition < n_conditions:
        raise IndexError(f"condition {condition} out of range; the agent has {n_conditions}")


def checked_noise(noise: np.ndarray, T: int, dU: int) -> np.ndarray:
    """``noise`` as float64 (N, T, dU); ValueError for any other shape."""
    noise = np.asarray(noise, dtype=np.float64)
    if noise.ndim != 3 or noise.shape[1:] != (T, dU):
        raise ValueError(f"noise must be (N, {T}, {dU}), got {noise.shape}")
    return noise
