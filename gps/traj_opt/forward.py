"""State–action marginals of linear-Gaussian controllers under linear-Gaussian dynamics."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gps.traj_opt.batch import ControllerBatch, CostBatch, DynamicsBatch
from gps.traj_opt.kernels import forward_kl_recursion, forward_recursion


@dataclass(frozen=True)
class Marginals:
    """Gaussian marginals of z_t = [x_t; u_t] for B conditions.

    Args:
        mean: μ_t, (B, T, dX+dU).
        cov: Σ_t, (B, T, dX+dU, dX+dU).
        dX: state dimension (z's first dX entries are the state).
    """

    mean: np.ndarray
    cov: np.ndarray
    dX: int


def forward_pass(dynamics: DynamicsBatch, controller: ControllerBatch) -> Marginals:
    """Propagate x_0 ~ N(μ_0, Σ_0) through u_t ~ N(K_t x_t + k_t, Σ_t) and the dynamics.

    μ_u = K μ_x + k, Σ_ux = K Σ_x, Σ_uu = K Σ_x Kᵀ + Σ;
    μ_x' = F μ_z + f, Σ_x' = F Σ_z Fᵀ + Σ^dyn (symmetrised).

    Args:
        dynamics: B conditions, F (B, T, dX, dX+dU).
        controller: B controllers, K (B, T, dU, dX).
    Returns:
        :class:`Marginals` with mean (B, T, dX+dU) and cov (B, T, dX+dU, dX+dU).
    """
    B, T, dU, dX = controller.K.shape
    mean = np.empty((B, T, dX + dU))
    cov = np.empty((B, T, dX + dU, dX + dU))
    c = np.ascontiguousarray
    forward_recursion(c(dynamics.F, dtype=np.float64), c(dynamics.f, dtype=np.float64),
                      c(dynamics.cov, dtype=np.float64), c(dynamics.x0_mean, dtype=np.float64),
                      c(dynamics.x0_cov, dtype=np.float64), c(controller.K, dtype=np.float64),
                      c(controller.k, dtype=np.float64), c(controller.cov, dtype=np.float64), mean, cov)
    return Marginals(mean=mean, cov=cov, dX=dX)


def forward_pass_and_kl(dynamics: DynamicsBatch, controller: ControllerBatch, reference: ControllerBatch
                        ) -> tuple[Marginals, np.ndarray]:
    """:func:`forward_pass` and :func:`gps.traj_opt.kl.trajectory_kl` of ``controller`` from ``reference``
    in one recursion (the dual search needs both after every backward pass).

    Returns:
        The marginals, and the KL (B,) summed over t (each step's term clipped at 0).
    """
    B, T, dU, dX = controller.K.shape
    mean = np.empty((B, T, dX + dU))
    cov = np.empty((B, T, dX + dU, dX + dU))
    kl = np.empty((B, T))
    c = np.ascontiguousarray
    forward_kl_recursion(c(dynamics.F, dtype=np.float64), c(dynamics.f, dtype=np.float64),
                         c(dynamics.cov, dtype=np.float64), c(dynamics.x0_mean, dtype=np.float64),
                         c(dynamics.x0_cov, dtype=np.float64), c(controller.K, dtype=np.float64),
                         c(controller.k, dtype=np.float64), c(controller.cov, dtype=np.float64),
                         c(controller.logdet_cov, dtype=np.float64), c(reference.K, dtype=np.float64),
                         c(reference.k, dtype=np.float64), c(reference.inv_cov, dtype=np.float64),
                         c(reference.logdet_cov, dtype=np.float64), mean, cov, kl)
    return Marginals(mean=mean, cov=cov, dX=dX), np.maximum(kl, 0.0).sum(axis=1)


def expected_cost(marginals: Marginals, cost: CostBatch) -> np.ndarray:
    """E[Σ_t 0.5 zᵀCz + cᵀz + const] under the Gaussian marginals (the Laplace estimate).

    = Σ_t [0.5 tr(C_t Σ_t) + 0.5 μ_tᵀ C_t μ_t + c_tᵀ μ_t + const_t].

    Args:
        marginals: mean (B, T, dXU), cov (B, T, dXU, dXU).
        cost: C (B, T, dXU, dXU), c (B, T, dXU), const (B, T).
    Returns:
        (B,).
    """
    mu = marginals.mean
    per_step = (0.5 * np.einsum("btij,btji->bt", cost.C, marginals.cov)
                + 0.5 * np.einsum("bti,btij,btj->bt", mu, cost.C, mu)
                + np.einsum("bti,bti->bt", cost.c, mu) + cost.const)
    return per_step.sum(axis=1)
