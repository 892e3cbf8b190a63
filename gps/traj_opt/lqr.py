"""The LQR backward pass on a (KL-augmented) quadratic cost, batched over conditions.

Notation: z = [x; u], B batch entries (conditions, or conditions × η candidates).
Internally the recursion works in homogeneous coordinates z̃ = [x; 1; u] so that
the value function 0.5 x̃ᵀ Ṽ x̃ (up to a constant) with x̃ = [x; 1] carries V (its x-block) and v
(its last column) in one matrix, and each time step is Q̃ = C̃ + F̃ᵀ Ṽ F̃, one Cholesky factorisation
of Q_uu (the PD test), Σ = Q_uu⁻¹ from that factor, [K k] = −Σ Q̃_us and the update of Ṽ. The
recursion is compiled (:mod:`gps.traj_opt.kernels`): per step it is two BLAS products of about
40 × 40 matrices, which numpy's per-call overhead used to outweigh.

The C-step solves for the deviation δu = u − K̄x − k̄ from its reference controller
(:func:`deviation_problem`), where the KL term is 0.5 η δuᵀP̄δu with no state coupling; see
:class:`DeviationProblem` for why the textbook coordinates fail at large η.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gps.traj_opt.batch import ControllerBatch, CostBatch, DynamicsBatch
from gps.traj_opt.kernels import backward_recursion, deviation_arrays


@dataclass(frozen=True)
class BackwardPassResult:
    """The controllers of a backward pass and which batch entries failed.

    Args:
        controller: K, k, Σ = Q_uu⁻¹, Σ⁻¹ = Q_uu, log det Σ; (B, T, ...). Entries that
            failed hold meaningless (but finite) values.
        failed: (B,) bool, True where some Q_uu_t was not positive definite.
    """

    controller: ControllerBatch
    failed: np.ndarray


def homogeneous_dynamics(dynamics: DynamicsBatch) -> np.ndarray:
    """F̃ with x̃_{t+1} = F̃_t z̃_t, rows [x'; 1], columns [x; 1; u]: (B, T, dX+1, dX+1+dU)."""
    F = dynamics.F
    B, T, dX, dXU = F.shape
    n = dX + 1
    F_tilde = np.zeros((B, T, n, dXU + 1))
    F_tilde[:, :, :dX, :dX] = F[..., :dX]
    F_tilde[:, :, :dX, dX] = dynamics.f
    F_tilde[:, :, :dX, n:] = F[..., dX:]
    F_tilde[:, :, dX, dX] = 1.0
    return F_tilde


def homogeneous_cost(C: np.ndarray, c: np.ndarray, dX: int) -> np.ndarray:
    """C̃ with 0.5 z̃ᵀ C̃ z̃ = 0.5 zᵀCz + cᵀz (constant dropped), layout [x; 1; u].

    Args:
        C: (..., dX+dU, dX+dU).
        c: (..., dX+dU).
    Returns:
        (..., dX+dU+1, dX+dU+1).
    """
    n = dX + 1
    out = np.zeros(C.shape[:-2] + (C.shape[-1] + 1, C.shape[-1] + 1))
    out[..., :dX, :dX] = C[..., :dX, :dX]
    out[..., :dX, n:] = C[..., :dX, dX:]
    out[..., n:, :dX] = C[..., dX:, :dX]
    out[..., n:, n:] = C[..., dX:, dX:]
    out[..., :dX, dX] = c[..., :dX]
    out[..., n:, dX] = c[..., dX:]
    out[..., dX, :dX] = c[..., :dX]
    out[..., dX, n:] = c[..., dX:]
    return out


def kl_cost(reference: ControllerBatch) -> np.ndarray:
    """−log p̄(u|x) up to a constant, as a homogeneous quadratic form, layout [x; 1; u].

    With G = [−K̄, −k̄, I] (so G z̃ = u − K̄x − k̄) and P̄ = Σ̄⁻¹, this is Gᵀ P̄ G:
    C_kl = [[K̄ᵀP̄K̄, −K̄ᵀP̄], [−P̄K̄, P̄]], c_kl = [K̄ᵀP̄k̄; −P̄k̄] (the (1,1) entry
    k̄ᵀP̄k̄ is an irrelevant constant).

    Returns:
        (B, T, dX+1+dU, dX+1+dU).
    """
    B, T, dU, dX = reference.K.shape
    G = np.concatenate([-reference.K, -reference.k[..., None], np.broadcast_to(np.eye(dU), (B, T, dU, dU))], axis=-1)
    return np.swapaxes(G, -1, -2) @ reference.inv_cov @ G


def lqr_backward(F_tilde: np.ndarray, cost_tilde: np.ndarray, kl_precision: np.ndarray | None = None,
                 eta: np.ndarray | None = None, entropy_weight: float = 0.0) -> BackwardPassResult:
    """Backward recursion for the cost C̃ = (C + η C_kl)/(η + ω) under x̃_{t+1} = F̃ z̃ (+ noise).

    ``C_kl`` is the quadratic form 0.5 uᵀ P̄ u: it acts on the action block only, which is what the KL
    term becomes in the deviation coordinates of :func:`deviation_problem` (u there is the deviation
    δu from the reference controller). Without ``kl_precision`` the cost is C itself.
    Q̃_t = C̃_t + F̃_tᵀ Ṽ_{t+1} F̃_t (Ṽ_T = 0), K_t = −Q_uu⁻¹ Q_ux, k_t = −Q_uu⁻¹ q_u, Σ_t = Q_uu⁻¹,
    Ṽ_t = Q̃_ss − Q̃_su Q_uu⁻¹ Q̃_us (s = [x; 1]), symmetrised each step; the transition noise changes
    no gain. Σ = Q_uu⁻¹ of the *normalised* cost C̃ is the maximum-entropy covariance,
    p(u|x) ∝ exp(−Q̃(x, u)): the minimiser of E[C̃] − H(p) = (E[l] + η E[KL(p‖p̄)] − ω H(p)) / (η + ω).

    The recursion itself runs on the unnormalised C + η C_kl (the recursion is linear in the cost, so
    K and k are the same) and Σ = (η + ω) (Q_uu^unnormalised)⁻¹ is rescaled at the end; this saves one
    array operation per step. Each step's Q_uu is Cholesky-factored as the positive-definiteness test;
    a batch entry with a non-PD (or non-finite) Q_uu_t is marked failed and its Q̃_t replaced by I for
    the rest of its recursion (to keep it finite); the other entries are unaffected.

    Args:
        F_tilde: (B, T, dX+1, dX+1+dU) from :func:`homogeneous_dynamics` (or :func:`deviation_problem`).
        cost_tilde: (B, T, dX+1+dU, dX+1+dU) from :func:`homogeneous_cost` (or :func:`deviation_problem`).
        kl_precision: P̄, (B, T, dU, dU), or None.
        eta: (B,) multipliers η > 0 (needed with ``kl_precision``).
        entropy_weight: ω ≥ 0.
    """
    B, T, n, m = F_tilde.shape
    dU, dX = m - n, n - 1
    if kl_precision is not None:
        eta = np.asarray(eta, dtype=np.float64).reshape(B)
        normaliser = eta + entropy_weight
    else:
        normaliser = np.ones(B)
    gains = np.empty((B, T, dU, n))  # Q_uu⁻¹ [Q_ux, q_u] = −[K, k]
    precision = np.empty((B, T, dU, dU))
    cov = np.empty((B, T, dU, dU))
    chol = np.empty((B, T, dU, dU))
    failed = np.zeros(B, dtype=bool)
    use_kl = kl_precision is not None
    with np.errstate(over="ignore", invalid="ignore"):  # overflow is detected in the recursion and marked failed
        backward_recursion(np.ascontiguousarray(F_tilde, dtype=np.float64),
                           np.ascontiguousarray(cost_tilde, dtype=np.float64),
                           np.ascontiguousarray(kl_precision, dtype=np.float64) if use_kl else np.zeros((1, 1, 1, 1)),
                           np.ascontiguousarray(eta, dtype=np.float64) if use_kl else np.zeros(B),
                           use_kl, gains, precision, cov, chol, failed)
    scale = normaliser[:, None, None, None]
    precision = 0.5 * (precision + np.swapaxes(precision, -1, -2)) / scale
    cov = 0.5 * (cov + np.swapaxes(cov, -1, -2)) * scale
    logdet_cov = dU * np.log(normaliser)[:, None] - 2.0 * np.log(np.diagonal(chol, axis1=-2, axis2=-1)).sum(-1)
    controller = ControllerBatch(K=-gains[..., :dX], k=-gains[..., dX], cov=cov, inv_cov=precision,
                                 logdet_cov=logdet_cov)
    return BackwardPassResult(controller=controller, failed=failed)


@dataclass(frozen=True)
class DeviationProblem:
    """The KL-constrained LQR problem in the deviation δu = u − K̄x − k̄ from the reference controller.

    With z̃ = [x; 1; u] = M_t [x; 1; δu], M_t = [[I, 0], [[K̄_t k̄_t], I]], the dynamics become the
    reference's closed loop F̃M, the cost MᵀC̃M, and −log p̄(u|x) = 0.5 δuᵀ P̄ δu + const: the KL term
    has no state coupling. In the original coordinates it is η [K̄ᵀP̄K̄, −K̄ᵀP̄; −P̄K̄, P̄], a huge
    quadratic at large η whose state terms cancel the value function's only approximately, so that
    Q_uu loses its positive definiteness to rounding (the Berkeley code's "failed to find a PD
    solution even for very large η"). Here Q_uu = C'_uu + η P̄ + F_uᵀ V F_u with V the value of a
    cost that stays O(1) in η, and η → ∞ returns the reference controller exactly.

    Args:
        F_tilde: closed-loop homogeneous dynamics F̃M, (B, T, dX+1, dX+1+dU).
        cost_tilde: MᵀC̃M, (B, T, dX+1+dU, dX+1+dU).
        kl_precision: P̄ = Σ̄⁻¹, (B, T, dU, dU).
        reference_gains: [K̄ k̄], (B, T, dU, dX+1); added back to the deviation's gains.
    """

    F_tilde: np.ndarray
    cost_tilde: np.ndarray
    kl_precision: np.ndarray
    reference_gains: np.ndarray

    def take(self, index: np.ndarray) -> "DeviationProblem":
        """The batch entries at ``index`` (1-D integer array)."""
        return DeviationProblem(self.F_tilde[index], self.cost_tilde[index], self.kl_precision[index],
                                self.reference_gains[index])


def deviation_problem(dynamics: DynamicsBatch, cost: CostBatch, reference: ControllerBatch) -> DeviationProblem:
    """Rewrite dynamics, cost and KL term in the deviation coordinates of :class:`DeviationProblem`."""
    B, T, dX, dXU = dynamics.F.shape
    n = dX + 1
    reference_gains = np.concatenate([reference.K, reference.k[..., None]], axis=-1)  # (B, T, dU, n)
    # F̃M = [F̃_s + F̃_u G, F̃_u] and Mᵀ C̃ M by blocks, G = [K̄ k̄]: C'_su = C_su + Gᵀ C_uu,
    # C'_ss = C_ss + C_su G + (C_su G)ᵀ + Gᵀ C_uu G (symmetrised: it is so only up to rounding).
    F_tilde = np.empty((B, T, n, dXU + 1))
    cost_tilde = np.empty((B, T, dXU + 1, dXU + 1))
    c = np.ascontiguousarray
    deviation_arrays(c(dynamics.F, dtype=np.float64), c(dynamics.f, dtype=np.float64), c(cost.C, dtype=np.float64),
                     c(cost.c, dtype=np.float64), reference_gains, F_tilde, cost_tilde)
    return DeviationProblem(F_tilde=F_tilde, cost_tilde=cost_tilde, kl_precision=reference.inv_cov,
                            reference_gains=reference_gains)


def deviation_backward(problem: DeviationProblem, eta: np.ndarray, entropy_weight: float = 0.0
                       ) -> BackwardPassResult:
    """One KL-augmented backward pass in deviation coordinates; the controllers are in the original ones.

    Args:
        problem: B batch entries.
        eta: (B,) multipliers η > 0.
        entropy_weight: ω ≥ 0.
    """
    result = lqr_backward(problem.F_tilde, problem.cost_tilde, problem.kl_precision, eta, entropy_weight)
    deviation = result.controller
    dX = deviation.K.shape[-1]
    controller = ControllerBatch(K=deviation.K + problem.reference_gains[..., :dX],
                                 k=deviation.k + problem.reference_gains[..., dX],
                                 cov=deviation.cov, inv_cov=deviation.inv_cov, logdet_cov=deviation.logdet_cov)
    return BackwardPassResult(controller=controller, failed=result.failed)


def _not_positive_definite(matrices: np.ndarray) -> np.ndarray:
    """(B,) bool: which of (B, d, d) matrices have no Cholesky factorisation (only on the failure path)."""
    bad = np.zeros(matrices.shape[0], dtype=bool)
    for b in range(matrices.shape[0]):  # rare path; batched cholesky does not say which entry failed
        try:
            np.linalg.cholesky(matrices[b])
        except np.linalg.LinAlgError:
            bad[b] = True
    return bad


def kl_backward_pass(dynamics: DynamicsBatch, cost: CostBatch, reference: ControllerBatch, eta: np.ndarray,
                     entropy_weight: float = 0.0) -> BackwardPassResult:
    """One backward pass on the KL-augmented cost C̃ = (C + η C_kl)/(η + ω), in deviation coordinates.

    Args:
        dynamics, cost, reference: batches of B conditions.
        eta: (B,) multipliers.
        entropy_weight: ω ≥ 0.
    """
    return deviation_backward(deviation_problem(dynamics, cost, reference), eta, entropy_weight)
