"""Compiled (numba) recursions of the C-step: the LQR backward pass, the forward pass (with the dual
search's KL) and the deviation problem's arrays.

At dX = 32, dU = 7 one time step of either recursion is two BLAS products of about 40 × 40 matrices and
a handful of 7 × 7 operations: in numpy each is a call with microseconds of overhead and batched over
at most a few conditions, so the overhead outweighed the arithmetic (5.5 ms per condition and pass).
Here each step is the same two BLAS products (``np.dot`` calls dgemm) and loops for the small parts,
one condition at a time. The arithmetic is that of the numpy recursions they replace (same products,
same symmetrisations; Σ = Q_uu⁻¹ from Q_uu's Cholesky factor rather than an LU solve); only rounding
differs (tests/test_cstep_dynamics_reference.py holds the results to 1e-9). ``cache=True`` keeps the compiled code between processes.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def _cholesky_in_place(A, L) -> bool:
    """L (d, d) ← the lower Cholesky factor of A (d, d); False when A is not (numerically) positive definite."""
    d = A.shape[0]
    for j in range(d):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:  # also NaN
            return False
        L[j, j] = np.sqrt(s)
        for i in range(j + 1, d):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / L[j, j]
        for i in range(j):
            L[i, j] = 0.0
    return True


@numba.njit(cache=True)
def _all_finite(A) -> bool:
    """Whether the 2-D array A holds no NaN or inf: its sum is finite iff its entries are, unless it overflows."""
    s = 0.0
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            s += A[i, j]
    if np.isfinite(s):
        return True
    return bool(np.isfinite(A).all())


@numba.njit(cache=True)
def _inverse_from_cholesky(L, inverse_lower, out) -> None:
    """out ← (L Lᵀ)⁻¹ = L⁻ᵀ L⁻¹, with L⁻¹ formed in ``inverse_lower`` (all (d, d))."""
    d = L.shape[0]
    for j in range(d):
        for i in range(d):
            inverse_lower[i, j] = 0.0
        inverse_lower[j, j] = 1.0 / L[j, j]
        for i in range(j + 1, d):
            s = 0.0
            for k in range(j, i):
                s -= L[i, k] * inverse_lower[k, j]
            inverse_lower[i, j] = s / L[i, i]
    for i in range(d):
        for j in range(i + 1):
            s = 0.0
            for k in range(i, d):  # L⁻¹ is lower triangular: rows k ≥ max(i, j)
                s += inverse_lower[k, i] * inverse_lower[k, j]
            out[i, j] = s
            out[j, i] = s


@numba.njit(cache=True)
def backward_recursion(F_tilde, cost_tilde, kl_precision, eta, use_kl, gains, precision, cov, chol, failed):
    """The recursion of :func:`gps.traj_opt.lqr.lqr_backward`, writing its outputs in place.

    Per entry b and step t (backwards): Q = F̃ᵀ Ṽ F̃ + C̃ (+ η_b P̄ on the action block when ``use_kl``);
    Q_uu's Cholesky factor is the positive-definiteness test; a non-PD Q_uu, or a non-finite factor or
    state rows of Q, marks b failed and replaces Q by I for the rest of b's recursion. Then Σ = Q_uu⁻¹,
    Q_uu⁻¹ [Q_ux q_u] (= −[K k]) and Ṽ = sym(Q_ss − Q_su Q_uu⁻¹ Q_us).

    Args:
        F_tilde: (B, T, n, m) with n = dX + 1, m = n + dU.
        cost_tilde: (B, T, m, m).
        kl_precision: (B, T, dU, dU) (read only when ``use_kl``).
        eta: (B,).
        use_kl: whether the KL term is added.
        gains: out, (B, T, dU, n).
        precision: out, Q_uu, (B, T, dU, dU).
        cov: out, Q_uu⁻¹, (B, T, dU, dU).
        chol: out, Q_uu's lower Cholesky factor, (B, T, dU, dU).
        failed: out, (B,) bool.
    """
    B, T, n, m = F_tilde.shape
    dU = m - n
    value = np.zeros((n, n))
    value_times_F = np.empty((n, m))
    Q = np.empty((m, m))
    Q_uu = np.empty((dU, dU))
    Q_us = np.empty((dU, n))
    Q_su = np.empty((n, dU))
    correction = np.empty((n, n))
    L = np.empty((dU, dU))
    inverse_lower = np.empty((dU, dU))
    for b in range(B):
        value[:, :] = 0.0
        failed[b] = False
        for t in range(T - 1, -1, -1):
            F = F_tilde[b, t]
            np.dot(value, F, value_times_F)
            np.dot(F.T, value_times_F, Q)
            Q += cost_tilde[b, t]
            if use_kl:
                for i in range(dU):
                    for j in range(dU):
                        Q[n + i, n + j] += eta[b] * kl_precision[b, t, i, j]
            Q_uu[:, :] = Q[n:, n:]
            bad = not _cholesky_in_place(Q_uu, L)
            if not bad:
                bad = not (_all_finite(L) and _all_finite(Q[:n, :]))
            if bad:
                failed[b] = True
                Q[:, :] = 0.0
                for i in range(m):
                    Q[i, i] = 1.0
                Q_uu[:, :] = Q[n:, n:]
                _cholesky_in_place(Q_uu, L)
            chol[b, t] = L
            precision[b, t] = Q_uu
            _inverse_from_cholesky(L, inverse_lower, cov[b, t])
            Q_us[:, :] = Q[n:, :n]
            Q_su[:, :] = Q[:n, n:]
            np.dot(cov[b, t], Q_us, gains[b, t])  # Q_uu⁻¹ Q_us
            np.dot(Q_su, gains[b, t], correction)
            for i in range(n):  # Ṽ = sym(Q_ss − Q_su Q_uu⁻¹ Q_us)
                for j in range(i + 1):
                    s = 0.5 * ((Q[i, j] - correction[i, j]) + (Q[j, i] - correction[j, i]))
                    value[i, j] = s
                    value[j, i] = s


@numba.njit(cache=True)
def forward_recursion(F, f, dynamics_cov, x0_mean, x0_cov, K, k, controller_cov, mean, cov) -> None:
    """The recursion of :func:`gps.traj_opt.forward.forward_pass`, writing mean (B, T, dX+dU) and
    cov (B, T, dX+dU, dX+dU) in place.

    Per step: Σ_ux = K Σ_x, Σ_uu = Σ_ux Kᵀ + Σ, μ_u = K μ_x + k; μ_x' = F μ_z + f and
    Σ_x' = sym(F Σ_z Fᵀ + Σ^dyn).

    Args:
        F: (B, T, dX, dX+dU); f: (B, T, dX); dynamics_cov: (B, T, dX, dX); x0_mean: (B, dX);
        x0_cov: (B, dX, dX); K: (B, T, dU, dX); k: (B, T, dU); controller_cov: (B, T, dU, dU).
    """
    _forward(F, f, dynamics_cov, x0_mean, x0_cov, K, k, controller_cov, mean, cov,
             False, K, k, controller_cov, np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)))


@numba.njit(cache=True)
def forward_kl_recursion(F, f, dynamics_cov, x0_mean, x0_cov, K, k, controller_cov, logdet_cov,
                         reference_K, reference_k, reference_precision, reference_logdet_cov, mean, cov, kl) -> None:
    """:func:`forward_recursion`, and per step the KL of :func:`gps.traj_opt.kl.trajectory_kl` (before its
    clipping at 0) from the reference controller, written into kl (B, T).

    Args:
        logdet_cov: log det Σ of the controller, (B, T).
        reference_K, reference_k, reference_precision, reference_logdet_cov: the reference's K̄ (B, T, dU, dX),
            k̄ (B, T, dU), P̄ = Σ̄⁻¹ (B, T, dU, dU) and log det Σ̄ (B, T).
    """
    _forward(F, f, dynamics_cov, x0_mean, x0_cov, K, k, controller_cov, mean, cov,
             True, reference_K, reference_k, reference_precision, reference_logdet_cov, logdet_cov, kl)


@numba.njit(cache=True)
def _forward(F, f, dynamics_cov, x0_mean, x0_cov, K, k, controller_cov, mean, cov,
             with_kl, reference_K, reference_k, reference_precision, reference_logdet_cov, logdet_cov, kl) -> None:
    B, T, dU, dX = K.shape
    m = dX + dU
    state_cov = np.empty((dX, dX))
    cross = np.empty((dU, dX))
    action_cov = np.empty((dU, dU))
    F_times_cov = np.empty((dX, m))
    next_cov = np.empty((dX, dX))
    gain_diff = np.empty((dU, dX))
    weighted_gain_diff = np.empty((dU, dX))
    gain_diff_cov = np.empty((dU, dX))
    mean_diff = np.empty(dU)
    for b in range(B):
        state_cov[:, :] = x0_cov[b]
        mean[b, 0, :dX] = x0_mean[b]
        for t in range(T):
            gain = K[b, t]
            z_cov = cov[b, t]
            np.dot(gain, state_cov, cross)  # Σ_ux = K Σ_x
            np.dot(cross, gain.T, action_cov)
            z_cov[:dX, :dX] = state_cov
            z_cov[dX:, :dX] = cross
            z_cov[:dX, dX:] = cross.T
            for i in range(dU):  # Σ_uu = Σ_ux Kᵀ + Σ
                for j in range(dU):
                    z_cov[dX + i, dX + j] = action_cov[i, j] + controller_cov[b, t, i, j]
            for i in range(dU):
                s = 0.0
                for l in range(dX):
                    s += gain[i, l] * mean[b, t, l]
                mean[b, t, dX + i] = s + k[b, t, i]
            if with_kl:
                # 0.5 [log det Σ̄ − log det Σ − dU + tr(P̄Σ) + (ΔKμ + Δk)ᵀP̄(ΔKμ + Δk) + ⟨P̄ΔK, ΔKΣ_x⟩]
                precision = reference_precision[b, t]
                for i in range(dU):
                    s = 0.0
                    for l in range(dX):
                        gain_diff[i, l] = reference_K[b, t, i, l] - gain[i, l]
                        s += gain_diff[i, l] * mean[b, t, l]
                    mean_diff[i] = s + (reference_k[b, t, i] - k[b, t, i])
                np.dot(precision, gain_diff, weighted_gain_diff)
                np.dot(gain_diff, state_cov, gain_diff_cov)
                trace = 0.0
                quadratic = 0.0
                for i in range(dU):
                    weighted = 0.0
                    for j in range(dU):
                        trace += precision[i, j] * controller_cov[b, t, i, j]
                        weighted += precision[i, j] * mean_diff[j]
                    quadratic += mean_diff[i] * weighted
                frobenius = 0.0
                for i in range(dU):
                    for l in range(dX):
                        frobenius += weighted_gain_diff[i, l] * gain_diff_cov[i, l]
                kl[b, t] = 0.5 * (reference_logdet_cov[b, t] - logdet_cov[b, t] - dU + trace + quadratic + frobenius)
            if t < T - 1:
                dynamics = F[b, t]
                for i in range(dX):
                    s = 0.0
                    for l in range(m):
                        s += dynamics[i, l] * mean[b, t, l]
                    mean[b, t + 1, i] = s + f[b, t, i]
                np.dot(dynamics, z_cov, F_times_cov)
                np.dot(F_times_cov, dynamics.T, next_cov)
                noise = dynamics_cov[b, t]
                for i in range(dX):  # Σ_x' = sym(F Σ_z Fᵀ + Σ^dyn)
                    for j in range(i + 1):
                        s = 0.5 * ((next_cov[i, j] + noise[i, j]) + (next_cov[j, i] + noise[j, i]))
                        state_cov[i, j] = s
                        state_cov[j, i] = s


@numba.njit(cache=True)
def deviation_arrays(F, f, C, c, reference_gains, F_tilde, cost_tilde) -> None:
    """The closed-loop dynamics F̃M and cost MᵀC̃M of :func:`gps.traj_opt.lqr.deviation_problem`, in place.

    Per entry and step, with G = [K̄ k̄] and the homogeneous layout [x; 1; u]: F̃ = [[F_x f F_u]; [0 1 0]],
    F̃_s += F̃_u G; C'_su = C_su + Gᵀ C_uu, C'_ss = sym(C_ss + C_su G + (C_su G)ᵀ + (Gᵀ C_uu) G).

    Args:
        F: (B, T, dX, dX+dU); f: (B, T, dX); C: (B, T, dX+dU, dX+dU); c: (B, T, dX+dU);
        reference_gains: G, (B, T, dU, dX+1).
        F_tilde: out, (B, T, dX+1, dX+1+dU); cost_tilde: out, (B, T, dX+1+dU, dX+1+dU).
    """
    B, T, dX, dXU = F.shape
    dU = dXU - dX
    n = dX + 1
    m = n + dU
    F_u = np.empty((n, dU))
    closed = np.empty((n, n))
    C_su = np.empty((n, dU))
    C_uu = np.empty((dU, dU))
    su_times_gains = np.empty((n, n))
    gains_T_C_uu = np.empty((n, dU))
    quadratic = np.empty((n, n))
    for b in range(B):
        for t in range(T):
            G = reference_gains[b, t]
            Ft = F_tilde[b, t]
            Ft[:dX, :dX] = F[b, t, :, :dX]
            Ft[:dX, dX] = f[b, t]
            Ft[:dX, n:] = F[b, t, :, dX:]
            Ft[dX, :] = 0.0
            Ft[dX, dX] = 1.0
            F_u[:, :] = Ft[:, n:]
            np.dot(F_u, G, closed)
            Ft[:, :n] += closed
            Ct = cost_tilde[b, t]
            Cb = C[b, t]
            # The homogeneous cost: [[C_xx c_x C_xu]; [c_xᵀ 0 c_uᵀ]; [C_ux c_u C_uu]].
            Ct[:dX, :dX] = Cb[:dX, :dX]
            Ct[:dX, n:] = Cb[:dX, dX:]
            Ct[n:, :dX] = Cb[dX:, :dX]
            Ct[n:, n:] = Cb[dX:, dX:]
            Ct[:dX, dX] = c[b, t, :dX]
            Ct[n:, dX] = c[b, t, dX:]
            Ct[dX, :dX] = c[b, t, :dX]
            Ct[dX, n:] = c[b, t, dX:]
            Ct[dX, dX] = 0.0
            C_su[:, :] = Ct[:n, n:]
            C_uu[:, :] = Ct[n:, n:]
            np.dot(C_su, G, su_times_gains)
            np.dot(G.T, C_uu, gains_T_C_uu)
            np.dot(gains_T_C_uu, G, quadratic)
            for i in range(n):  # C'_ss, symmetrised
                for j in range(i + 1):
                    upper = ((Ct[i, j] + su_times_gains[i, j]) + su_times_gains[j, i]) + quadratic[i, j]
                    lower = ((Ct[j, i] + su_times_gains[j, i]) + su_times_gains[i, j]) + quadratic[j, i]
                    Ct[i, j] = 0.5 * (upper + lower)
                    Ct[j, i] = Ct[i, j]
            for i in range(n):
                for j in range(dU):
                    s = C_su[i, j] + gains_T_C_uu[i, j]
                    Ct[i, n + j] = s
                    Ct[n + j, i] = s
