"""State–action marginals of linear-Gaussian controllers under linear-Gaussian dynamics."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gps.traj_opt.batch import ControllerBatch, CostBatch, DynamicsBatch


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
    K, k = controller.K, controller.k
    B, T, dU, dX = K.shape
    F = dynamics.F
    F_T = np.swapaxes(F, -1, -2)
    K_T = np.swapaxes(K, -1, -2)
    mean = np.empty((B, T, dX + dU, 1))  # column vectors, so that matmul applies
    cov = np.empty((B, T, dX + dU, dX + dU))
    mean[:, 0, :dX, 0] = dynamics.x0_mean
    cov[:, 0, :dX, :dX] = dynamics.x0_cov
    F_times_cov = np.empty((B, dX, dX + dU))
    for t in range(T):
        state_cov = cov[:, t, :dX, :dX]
        cross = cov[:, t, dX:, :dX]  # Σ_ux
        np.matmul(K[:, t], state_cov, out=cross)
        cov[:, t, :dX, dX:] = np.swapaxes(cross, -1, -2)
        np.matmul(cross, K_T[:, t], out=cov[:, t, dX:, dX:])
        cov[:, t, dX:, dX:] += controller.cov[:, t]
        np.matmul(K[:, t], mean[:, t, :dX], out=mean[:, t, dX:])
        mean[:, t, dX:, 0] += k[:, t]
        if t < T - 1:
            np.matmul(F[:, t], mean[:, t], out=mean[:, t + 1, :dX])
            mean[:, t + 1, :dX, 0] += dynamics.f[:, t]
            np.matmul(F[:, t], cov[:, t], out=F_times_cov)
            next_cov = cov[:, t + 1, :dX, :dX]
            np.matmul(F_times_cov, F_T[:, t], out=next_cov)
            next_cov += dynamics.cov[:, t]
            next_cov += np.swapaxes(next_cov, -1, -2)  # numpy buffers the overlapping operand
            next_cov *= 0.5
    return Marginals(mean=mean[..., 0], cov=cov, dX=dX)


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
