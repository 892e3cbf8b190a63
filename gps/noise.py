"""Temporally smoothed exploration noise for rollouts, standard normal at every time step.

A controller's covariance Σ_t is the variance of the action it adds at step t only if the noise it
multiplies, ε_t, has unit variance at every t. Smoothing white noise with a Gaussian time filter and
rescaling each series by its own standard deviation over time (the reference code's
``smooth_noise_renormalize``) gets the interior right but not the ends of the horizon, where the
filter's edge rule changes its gain: with nearest-value or reflecting edges ε_0 and ε_{T−1} have
about 2.5 times the variance of the rest at σ = 1.5 steps. PI², which re-estimates Σ_t from the
samples' actions, then reads that excess as exploration the controller asked for and grows Σ_0 and
Σ_{T−1} by it every iteration. Here the filter is a (T, T) linear map with zero-padded edges whose
rows are normalised to unit length, so that every ε_t is exactly standard normal and neighbouring
steps are correlated as the filter says.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter1d


def smoothing_filter(T: int, smoothing: float) -> np.ndarray:
    """(T, T) A with ε = A w for white w: the Gaussian filter of standard deviation ``smoothing`` steps
    (zero-padded edges, truncated at 4 σ), each row scaled to unit norm so that Var ε_t = 1."""
    A = gaussian_filter1d(np.eye(int(T)), sigma=float(smoothing), axis=0, mode="constant")
    return A / np.linalg.norm(A, axis=1, keepdims=True)


def make_noise(rng: np.random.Generator, N: int, T: int, dU: int, smoothing: float) -> np.ndarray:
    """Exploration noise: standard normal at every step and, for ``smoothing`` > 0, correlated in time.

    Args:
        rng: the random generator to draw from (its state advances by N·T·dU normals).
        N: number of rollouts.
        T: time steps per rollout.
        dU: action dimension.
        smoothing: σ of the Gaussian time filter in steps (:func:`smoothing_filter`); 0 gives white
            noise.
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
        noise = np.einsum("ts,nsd->ntd", smoothing_filter(int(T), smoothing), noise)
    return noise
