"""Linearising the global policy around the samples: π̄_i(u | x) = N(K̄_t x + k̄_t, Σ̄_t) per condition.

The same GMM → NIW machinery as the dynamics prior (``gps.dynamics.mixture_prior``): a mixture over
the joint vectors [x; μ_θ(o)] of the iteration's samples (all conditions pooled) gives, at each step,
the prior of a per-step regression of μ_θ(o_t) on x_t; the conditional gives K̄, k̄, and Σ̄ is the
regression's residual covariance plus the policy's own covariance Σ_π.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from gps.controllers.linear_gaussian import LinearGaussianController
from gps.dynamics.mixture_prior import NormalisedMixture, fit_normalised_mixture, mixture_niw_prior
from gps.dynamics.niw import fit_linear_gaussian


@dataclass(frozen=True)
class PolicyLinearizationConfig:
    """Settings of the policy prior (a GMM over [x; μ_θ(o)]) and the per-step regression.

    Args:
        max_clusters: upper bound on the mixture's clusters.
        min_points_per_cluster: K = clip(points // this, 1, max_clusters).
        strength: pseudo-observation count of the prior.
        regularization: added to the x block of each step's joint covariance.
        std_floor: lower bound on the normalisation's per-dimension std.
        mixture_max_iterations: EM cap for a cold fit.
        mixture_warm_max_iterations: EM cap when warm-started from the last iteration's mixture.
        mixture_tolerance: EM stopping tolerance (mean log-likelihood per point).
        mixture_reg_covar: added to each cluster covariance (normalised units).
    """

    max_clusters: int = 20
    min_points_per_cluster: int = 40
    strength: float = 1.0
    regularization: float = 1e-6
    std_floor: float = 1e-6
    mixture_max_iterations: int = 100
    mixture_warm_max_iterations: int = 2
    mixture_tolerance: float = 1e-3
    mixture_reg_covar: float = 1e-6

    def __post_init__(self) -> None:
        for name in ("max_clusters", "min_points_per_cluster", "mixture_max_iterations",
                     "mixture_warm_max_iterations"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)}")
        for name in ("strength", "std_floor", "mixture_tolerance"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        for name in ("regularization", "mixture_reg_covar"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be non-negative, got {getattr(self, name)}")


def joint_points(X: np.ndarray, policy_mean: np.ndarray) -> np.ndarray:
    """[x_t; μ_θ(o_t)] per step, (T, N, dX+dU), from X (N, T, dX) and policy_mean (N, T, dU)."""
    return np.swapaxes(np.concatenate([X, policy_mean], axis=-1), 0, 1)


def fit_policy_prior(X: Sequence[np.ndarray], policy_mean: Sequence[np.ndarray], seed: int,
                     previous: NormalisedMixture | None, config: PolicyLinearizationConfig) -> NormalisedMixture:
    """The mixture over the pooled [x; μ_θ] of every condition's samples (lists of (N, T, ·) arrays)."""
    points = np.concatenate([np.concatenate([x, mu], axis=-1).reshape(-1, x.shape[-1] + mu.shape[-1])
                             for x, mu in zip(X, policy_mean)])
    return fit_normalised_mixture(
        points, seed, previous, max_clusters=config.max_clusters,
        min_points_per_cluster=config.min_points_per_cluster, std_floor=config.std_floor,
        max_iterations=config.mixture_max_iterations, warm_max_iterations=config.mixture_warm_max_iterations,
        tolerance=config.mixture_tolerance, reg_covar=config.mixture_reg_covar)


def linearize_policy(X: np.ndarray, policy_mean: np.ndarray, policy_covariance: np.ndarray,
                     prior: NormalisedMixture, config: PolicyLinearizationConfig) -> LinearGaussianController:
    """π̄(u | x) fitted to one condition's samples.

    Args:
        X: states, (N, T, dX).
        policy_mean: μ_θ(o) at those states, (N, T, dU).
        policy_covariance: Σ_π, (dU, dU).
        prior: from :func:`fit_policy_prior`.
    Returns:
        A controller with K̄ (T, dU, dX), k̄ (T, dU), Σ̄ (T, dU, dU) = residual + Σ_π.
    """
    dX = X.shape[-1]
    points = joint_points(X, policy_mean)
    niw = mixture_niw_prior(prior, points, config.strength)
    conditional = fit_linear_gaussian(points, dX, niw, config.regularization)
    cov = conditional.cov + np.asarray(policy_covariance)[None]
    return LinearGaussianController.from_covariance(conditional.gain, conditional.offset, cov)
