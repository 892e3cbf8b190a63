"""The physics dynamics prior: a linearisation of the known dynamics as a normal-inverse-Wishart prior of the
per-step regression, alone or pooled with the GMM prior.

An agent that can linearise its own control step (``gps.task.LinearisesDynamics``) gives, around the
iteration's mean trajectory, x_{t+1} ≈ F_t [x_t; u_t] + f_t. At each step t the prior is a Gaussian
over the tuple y = [x_t; u_t; x_{t+1}] with

    input block  (x_t, u_t):  mean  x̄u_t (the samples' mean),  covariance  P = S̄ + ε diag(V),
    output block x_{t+1}:     mean  F_t x̄u_t + f_t,           covariance  F_t P F_tᵀ + W,
    cross block:              F_t P,

so that conditioning it on the inputs gives back exactly F_t. S̄ is the samples' input covariance
about each step's mean, pooled over the steps (full rank even with 2 samples, and of the size of one
step's spread); V is the inputs' variance over all samples and steps and ε = 1e-3 keeps P invertible
where the samples do not move at all (one sample); W is the covariance of the samples' residuals from
the linear models about each step's mean residual, pooled over the steps, plus a floor. The prior
counts as ``strength`` pseudo-observations of this Gaussian: Φ = strength · Σ, m = n0 = strength. With
N samples the MAP joint covariance is ≈ (N S_t + strength Σ) / (N + strength): the regression's gain
is a scatter-weighted average of the samples' own and F_t, and it is F_t in every direction the
samples do not span.

``gmm+physics`` pools the two priors as two sets of pseudo-observations (:func:`pooled_niw`): their
counts add, their means average by count and their scatters add, with the spread between the two
means. So the GMM's covariance, which knows what the data showed (contacts, clipping), and the
physics model, which knows the directions no sample explored, each enter with their own weight.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from gps.dynamics.niw import NormalInverseWishart

#: ε: the share of the inputs' overall variance added to the pooled input covariance's diagonal.
INPUT_VARIANCE_SHARE = 1e-3
#: Added to the residual covariance's diagonal (data units²).
RESIDUAL_FLOOR = 1e-8


class PhysicsLinearisation(NamedTuple):
    """x_{t+1} ≈ F_t [x_t; u_t] + f_t for every step, from the agent.

    Args:
        F: (T, dX, dX + dU).
        f: (T, dX).
    """

    F: np.ndarray
    f: np.ndarray


def check_linearisation(F: np.ndarray, f: np.ndarray, T: int, dX: int, dU: int) -> PhysicsLinearisation:
    """The agent's (F, f) as float64, checked: shapes (T, dX, dX + dU) and (T, dX), finite on steps 0..T-2."""
    F = np.asarray(F, dtype=np.float64)
    f = np.asarray(f, dtype=np.float64)
    if F.shape != (T, dX, dX + dU) or f.shape != (T, dX):
        raise ValueError(f"the agent's linearisation must be F ({T}, {dX}, {dX + dU}) and f ({T}, {dX}), "
                         f"got {F.shape} and {f.shape}")
    if not (np.isfinite(F[:-1]).all() and np.isfinite(f[:-1]).all()):
        raise ValueError("the agent's linearisation contains NaN or infinite values")
    return PhysicsLinearisation(F=F, f=f)


def physics_niw_prior(model: PhysicsLinearisation, tuples: np.ndarray, strength: float) -> NormalInverseWishart:
    """The physics NIW prior of every transition.

    Args:
        model: the linearisation, F (T, dX, dX + dU), f (T, dX); steps 0..T-2 are used.
        tuples: the samples' transitions [x_t; u_t; x_{t+1}], (T-1, N, 2 dX + dU) (``transition_tuples``).
        strength: pseudo-observation count (> 0).

    Returns:
        (μ0 (T-1, D), Φ (T-1, D, D), m (T-1,), n0 (T-1,)), D = 2 dX + dU.
    """
    steps, N, D = tuples.shape
    dX = model.F.shape[1]
    d_in = D - dX
    F, f = model.F[:steps], model.f[:steps]
    inputs, outputs = tuples[:, :, :d_in], tuples[:, :, d_in:]
    input_mean = inputs.mean(axis=1)
    centred = inputs - input_mean[:, None]
    pooled = np.einsum("tni,tnj->ij", centred, centred) / (steps * N)  # S̄
    overall = inputs.reshape(-1, d_in).var(axis=0)
    P = pooled + np.diag(INPUT_VARIANCE_SHARE * overall + 1e-12)
    residuals = outputs - (np.einsum("toi,tni->tno", F, inputs) + f[:, None])
    residuals -= residuals.mean(axis=1, keepdims=True)
    W = np.einsum("tni,tnj->ij", residuals, residuals) / (steps * N) + RESIDUAL_FLOOR * np.eye(dX)
    FP = F @ P  # (T-1, dX, d_in)
    cov = np.empty((steps, D, D))
    cov[:, :d_in, :d_in] = P
    cov[:, d_in:, :d_in] = FP
    cov[:, :d_in, d_in:] = np.swapaxes(FP, 1, 2)
    cov[:, d_in:, d_in:] = FP @ np.swapaxes(F, 1, 2) + W
    cov = 0.5 * (cov + np.swapaxes(cov, 1, 2))
    mean = np.concatenate([input_mean, np.einsum("toi,ti->to", F, input_mean) + f], axis=1)
    counts = np.full(steps, float(strength))
    return NormalInverseWishart(mean=mean, scatter=strength * cov, mean_count=counts, scatter_count=counts.copy())


def pooled_niw(first: NormalInverseWishart, second: NormalInverseWishart) -> NormalInverseWishart:
    """Two NIW priors pooled as two sets of pseudo-observations: m = m₁ + m₂, n0 = n0₁ + n0₂,
    μ0 = (m₁ μ₁ + m₂ μ₂) / m, Φ = Φ₁ + Φ₂ + m₁ m₂ / m · (μ₁ − μ₂)(μ₁ − μ₂)ᵀ (per step)."""
    m1, m2 = first.mean_count, second.mean_count
    m = m1 + m2
    w1 = np.where(m > 0, m1 / np.where(m > 0, m, 1.0), 0.5)
    mean = w1[:, None] * first.mean + (1.0 - w1)[:, None] * second.mean
    shift = first.mean - second.mean
    spread = np.where(m > 0, m1 * m2 / np.where(m > 0, m, 1.0), 0.0)
    scatter = first.scatter + second.scatter + spread[:, None, None] * shift[:, :, None] * shift[:, None, :]
    return NormalInverseWishart(mean=mean, scatter=scatter, mean_count=m,
                                scatter_count=first.scatter_count + second.scatter_count)
