"""Linearising the global policy around the samples: π̄_i(u | x) = N(K̄_t x + k̄_t, Σ̄_t) per condition.

The same GMM → NIW machinery as the dynamics prior (``gps.dynamics.mixture_prior``): a mixture over
the joint vectors [x; μ_θ(o)] of the iteration's samples (all conditions pooled) gives, at each step,
the prior of a per-step regression of μ_θ(o_t) on x_t; the conditional gives K̄, k̄, and Σ̄_t is the
regression's residual covariance plus the policy's own covariance at that step, Σ_π,t.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from gps.controllers.linear_gaussian import LinearGaussianController
from gps.dynamics.mixture_prior import (MixturePriorConfig, NormalisedMixture, fit_normalised_mixture,
                                        mixture_niw_prior)
from gps.dynamics.niw import fit_linear_gaussian


@dataclass(frozen=True)
class PolicyLinearizationConfig(MixturePriorConfig):
    """Settings of the policy prior (a GMM over [x; μ_θ(o)]) and the per-step regression: the shared
    mixture-prior settings (``regularization`` acts on the x block), refitted warm for 2 EM steps."""

    mixture_warm_max_iterations: int = 2


def joint_points(X: np.ndarray, policy_mean: np.ndarray) -> np.ndarray:
    """[x_t; μ_θ(o_t)] per step, (T, N, dX+dU), from X (N, T, dX) and policy_mean (N, T, dU)."""
    return np.swapaxes(np.concatenate([X, policy_mean], axis=-1), 0, 1)


def fit_policy_prior(X: Sequence[np.ndarray], policy_mean: Sequence[np.ndarray], seed: int,
                     previous: NormalisedMixture | None, config: PolicyLinearizationConfig) -> NormalisedMixture:
    """The mixture over the pooled [x; μ_θ] of every condition's samples (lists of (N, T, ·) arrays)."""
    points = np.concatenate([np.concatenate([x, mu], axis=-1).reshape(-1, x.shape[-1] + mu.shape[-1])
                             for x, mu in zip(X, policy_mean)])
    return fit_normalised_mixture(points, seed, previous, config)


def linearize_policy(X: np.ndarray, policy_mean: np.ndarray, policy_covariance: np.ndarray,
                     prior: NormalisedMixture, config: PolicyLinearizationConfig) -> LinearGaussianController:
    """π̄(u | x) fitted to one condition's samples.

    Args:
        X: states, (N, T, dX).
        policy_mean: μ_θ(o) at those states, (N, T, dU).
        policy_covariance: Σ_π,t, (T, dU, dU).
        prior: from :func:`fit_policy_prior`.
    Returns:
        A controller with K̄ (T, dU, dX), k̄ (T, dU), Σ̄_t (T, dU, dU) = residual_t + Σ_π,t.
    """
    T, dX = X.shape[1:]
    dU = policy_mean.shape[-1]
    policy_covariance = np.asarray(policy_covariance, dtype=np.float64)
    if policy_covariance.shape != (T, dU, dU):
        raise ValueError(f"policy_covariance must be ({T}, {dU}, {dU}), got {policy_covariance.shape}")
    points = joint_points(X, policy_mean)
    niw = mixture_niw_prior(prior, points, config.strength)
    conditional = fit_linear_gaussian(points, dX, niw, config.regularization)
    cov = conditional.cov + policy_covariance
    return LinearGaussianController.from_covariance(conditional.gain, conditional.offset, cov)
