"""Normal-inverse-Wishart MAP fits of per-time-step joint Gaussians and their linear-Gaussian conditionals.

Generic: a "point" is a joint vector [inputs; outputs]; nothing here knows about states or actions,
so the same code fits dynamics (inputs (x_t, u_t), outputs x_{t+1}) and linearises policies
(inputs x_t, outputs u_t).

The MAP covariance follows the Berkeley GPS ``gauss_fit_joint_prior``: with the empirical mean x̄ and
the (biased, 1/N) empirical covariance S of the N points of one step,

    Σ = (N S + Φ + N m / (N + m) (x̄ − μ0)(x̄ − μ0)ᵀ) / (N + n0),

and the joint mean is the empirical mean x̄ (as in Berkeley; the prior enters through Σ only).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class NormalInverseWishart(NamedTuple):
    """Per-time-step normal-inverse-Wishart prior; unpacks as (μ0, Φ, m, n0).

    Args:
        mean: prior mean μ0, (T, d).
        scatter: prior scatter matrix Φ (a covariance times its pseudo-count), (T, d, d).
        mean_count: pseudo-count m of the prior mean, (T,).
        scatter_count: pseudo-count (degrees of freedom) n0 of the prior scatter, (T,).
    """

    mean: np.ndarray
    scatter: np.ndarray
    mean_count: np.ndarray
    scatter_count: np.ndarray

    @classmethod
    def uninformative(cls, T: int, d: int) -> "NormalInverseWishart":
        """The zero prior (Φ = 0, m = n0 = 0): the MAP fit reduces to plain maximum likelihood."""
        return cls(mean=np.zeros((T, d)), scatter=np.zeros((T, d, d)), mean_count=np.zeros(T),
                   scatter_count=np.zeros(T))


class LinearGaussianConditional(NamedTuple):
    """Per-time-step conditional outputs ~ N(gain · inputs + offset, cov).

    Args:
        gain: (T, d_out, d_in).
        offset: (T, d_out).
        cov: (T, d_out, d_out), symmetric.
    """

    gain: np.ndarray
    offset: np.ndarray
    cov: np.ndarray


def _symmetrise(matrices: np.ndarray) -> np.ndarray:
    """0.5 (A + Aᵀ) of (..., d, d), with one temporary."""
    out = matrices + np.swapaxes(matrices, -1, -2)
    out *= 0.5
    return out


def map_joint_gaussian(points: np.ndarray, prior: NormalInverseWishart | None = None
                       ) -> tuple[np.ndarray, np.ndarray]:
    """MAP joint mean and covariance of each time step's points under an NIW prior.

    Args:
        points: (T, N, d) joint vectors, N points per time step.
        prior: per-step NIW prior with arrays (T, d), (T, d, d), (T,), (T,); None for plain maximum
            likelihood (empirical mean and 1/N covariance).

    Returns:
        mean: (T, d), the empirical mean of each step.
        cov: (T, d, d), symmetric.
    """
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 3:
        raise ValueError(f"points must have shape (T, N, d), got {points.shape}")
    T, N, d = points.shape
    if N < 1:
        raise ValueError("points must hold at least one point per time step")
    mean = points.mean(axis=1)
    centred = points - mean[:, None, :]
    scatter = np.swapaxes(centred, 1, 2) @ centred  # N S, (T, d, d)
    if prior is None:
        return mean, _symmetrise(scatter / N)
    prior_mean, prior_scatter, mean_count, scatter_count = (np.asarray(a, dtype=np.float64) for a in prior)
    for name, value, shape in (("mean", prior_mean, (T, d)), ("scatter", prior_scatter, (T, d, d)),
                               ("mean_count", mean_count, (T,)), ("scatter_count", scatter_count, (T,))):
        if value.shape != shape:
            raise ValueError(f"prior {name} has shape {value.shape}, expected {shape}")
    denominator = N + scatter_count
    if np.any(denominator <= 0):
        raise ValueError("prior scatter_count n0 must satisfy N + n0 > 0 at every time step")
    mean_shift = mean - prior_mean
    mean_weight = np.where(N + mean_count > 0, N * mean_count / np.maximum(N + mean_count, 1e-300), 0.0)
    cov = scatter  # (N S + Φ + w (x̄ − μ0)(x̄ − μ0)ᵀ) / (N + n0), in place
    cov += prior_scatter
    cov += (mean_weight[:, None, None] * mean_shift[:, :, None]) * mean_shift[:, None, :]
    cov /= denominator[:, None, None]
    return mean, _symmetrise(cov)


def condition_on_inputs(mean: np.ndarray, cov: np.ndarray, n_inputs: int, regularization: float = 0.0
                        ) -> LinearGaussianConditional:
    """Condition a joint Gaussian over [inputs; outputs] on the inputs, per time step.

    Only the input block is regularised: Σ_ii + regularization · I. Then gain = Σ_oi Σ_ii⁻¹,
    offset = μ_o − gain μ_i, cov = Σ_oo − gain Σ_ii gainᵀ (symmetrised).

    Args:
        mean: (T, d).
        cov: (T, d, d).
        n_inputs: d_in, the number of leading entries that are inputs; d_out = d − d_in.
        regularization: added to the diagonal of the input block.

    Returns:
        The conditional, with gain (T, d_out, d_in), offset (T, d_out), cov (T, d_out, d_out).
    """
    d = mean.shape[-1]
    if not 0 < n_inputs < d:
        raise ValueError(f"n_inputs must lie in (0, {d}), got {n_inputs}")
    cov_inputs = cov[:, :n_inputs, :n_inputs] + regularization * np.eye(n_inputs)
    cov_inputs_outputs = cov[:, :n_inputs, n_inputs:]
    try:
        gain = np.swapaxes(np.linalg.solve(cov_inputs, cov_inputs_outputs), 1, 2)
    except np.linalg.LinAlgError as error:
        raise ValueError("input covariance block is singular; use a prior or a positive regularization"
                         ) from error
    offset = mean[:, n_inputs:] - np.einsum("toi,ti->to", gain, mean[:, :n_inputs])
    # gain Σ_ii gainᵀ = gain Σ_io because gain Σ_ii = Σ_oi (with the regularised Σ_ii, as Berkeley).
    conditional_cov = cov[:, n_inputs:, n_inputs:] - gain @ cov_inputs @ np.swapaxes(gain, 1, 2)
    return LinearGaussianConditional(gain=gain, offset=offset, cov=_symmetrise(conditional_cov))


def fit_linear_gaussian(points: np.ndarray, n_inputs: int, prior: NormalInverseWishart | None = None,
                        regularization: float = 0.0) -> LinearGaussianConditional:
    """MAP-fit each step's joint Gaussian and condition it on the inputs.

    Args:
        points: (T, N, d) joint vectors [inputs (d_in); outputs (d_out)].
        n_inputs: d_in.
        prior: per-step NIW prior, or None for plain regression.
        regularization: added to the input block's diagonal before conditioning.

    Returns:
        gain (T, d_out, d_in), offset (T, d_out), cov (T, d_out, d_out).
    """
    mean, cov = map_joint_gaussian(points, prior)
    return condition_on_inputs(mean, cov, n_inputs, regularization)
