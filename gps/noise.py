"""Temporally smoothed, unit-variance exploration noise for rollouts."""

from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter1d


def make_noise(rng: np.random.Generator, N: int, T: int, dU: int, smoothing: float) -> np.ndarray:
    """Standard-normal noise, smoothed along time and rescaled to unit variance.

    Each (sample, action-dimension) series is filtered with a Gaussian of
    standard deviation ``smoothing`` time steps (edges: ``mode="nearest"``)
    and then divided by its own standard deviation over time, so that a
    controller's covariance Σ_t keeps its meaning as the action variance.

    Args:
        rng: the random generator to draw from (its state advances).
        N: number of rollouts.
        T: time steps per rollout.
        dU: action dimension.
        smoothing: σ of the Gaussian time filter in steps; 0 gives white noise.
    Returns:
        noise, (N, T, dU), float64.
    """
    for name, value in (("N", N), ("T", T), ("dU", dU)):
        if int(value) != value or value <= 0:
            raise ValueError(f"make_noise: {name} must be a positive integer, got {value!r}")
    if not smoothing >= 0:
        raise ValueError(f"make_noise: smoothing must be >= 0 steps, got {smoothing!r}")
    noise = rng.standard_normal((int(N), int(T), int(dU)))
    if smoothing > 0 and T > 1:
        noise = gaussian_filter1d(noise, sigma=float(smoothing), axis=1, mode="nearest")
        std = noise.std(axis=1, keepdims=True)
        # A series can only be constant (std 0) in degenerate draws; leave it unscaled.
        noise /= np.where(std > 0, std, 1.0)
    return noise
