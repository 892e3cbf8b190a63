"""Closed-form KL between linear-Gaussian trajectory distributions (Berkeley GPS ``traj_distr_kl``)."""

from __future__ import annotations

import numpy as np

from gps.traj_opt.batch import ControllerBatch
from gps.traj_opt.forward import Marginals


def trajectory_kl(marginals: Marginals, controller: ControllerBatch, reference: ControllerBatch,
                  per_step: bool = False) -> np.ndarray:
    """Σ_t E_{x_t ~ p}[KL(p(u_t|x_t) ‖ p̄(u_t|x_t))] under the new controller's state marginals.

    Per step, with ΔK = K̄ − K, Δk = k̄ − k, P̄ = Σ̄⁻¹ and x ~ N(μ, Σ_x):
    0.5 [log det Σ̄ − log det Σ − dU + tr(P̄ Σ) + (ΔK μ + Δk)ᵀ P̄ (ΔK μ + Δk) + tr(ΔKᵀ P̄ ΔK Σ_x)],
    clipped at 0 against rounding.

    Args:
        marginals: of the new controller p under the dynamics, mean (B, T, dX+dU), cov (B, T, ., .).
        controller: p, (B, T, ...).
        reference: p̄, (B, T, ...) (the previous controller, or the linearised global policy).
        per_step: return the (B, T) terms instead of their sum.
    Returns:
        (B,) or (B, T).
    """
    dX = marginals.dX
    dU = controller.K.shape[2]
    state_mean = marginals.mean[..., :dX]
    state_cov = marginals.cov[..., :dX, :dX]
    gain_diff = reference.K - controller.K  # ΔK, (B, T, dU, dX)
    offset_diff = reference.k - controller.k
    precision = reference.inv_cov
    mean_diff = (gain_diff @ state_mean[..., None])[..., 0] + offset_diff  # ΔK μ + Δk, (B, T, dU)
    weighted_diff = (precision @ mean_diff[..., None])[..., 0]
    # Both traces are Frobenius products: tr(P̄Σ) (symmetric factors), tr(ΔKᵀP̄ΔKΣ_x) = ⟨P̄ΔK, ΔKΣ_x⟩.
    kl = 0.5 * (reference.logdet_cov - controller.logdet_cov - dU
                + (precision * controller.cov).sum(axis=(-1, -2))
                + (mean_diff * weighted_diff).sum(axis=-1)
                + ((precision @ gain_diff) * (gain_diff @ state_cov)).sum(axis=(-1, -2)))
    kl = np.maximum(kl, 0.0)
    return kl if per_step else kl.sum(axis=1)
