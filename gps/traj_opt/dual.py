"""The C-step: KL-constrained LQR with a per-condition dual search on η."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from gps.checks import non_negative, require
from gps.config import Config
from gps.controllers.linear_gaussian import LinearGaussianController
from gps.costs.base import QuadraticCost
from gps.dynamics.linear_gaussian import LinearGaussianDynamics
from gps.traj_opt.batch import ControllerBatch, CostBatch, DynamicsBatch
from gps.traj_opt.errors import TrajOptError
from gps.traj_opt.forward import Marginals, forward_pass, forward_pass_and_kl
from gps.traj_opt.lqr import deviation_backward, deviation_problem

# Before a bracket is found, a step in log η is −g / slope with g = log(KL / target); far
# from the reference KL ∝ η⁻² (the controller moves O(1/η)), hence this first slope.
_DEFAULT_LOG_SLOPE = -2.0
_MAX_LOG_STEP = np.log(1e4)


@dataclass(frozen=True)
class TrajOptResult:
    """What the C-step produced, per condition.

    Args:
        controllers: the new controllers, M of them.
        eta: (M,) final multipliers.
        kl: (M,) achieved KL(new ‖ reference), summed over t.
        backward_passes: (M,) backward passes that condition took part in (non-PD retries included).
        converged: (M,) True if KL is within tolerance of the target, or below it at min_eta.
        batched_passes: number of batched backward(+forward) passes run for all conditions together.
        marginals: state–action marginals of the new controllers under the given dynamics, (M, T, ...).
        kept_reference: condition → why no controller could be computed for it; those conditions keep
            their reference controller (KL 0, the one point the constraint always admits).
    """

    controllers: list[LinearGaussianController]
    eta: np.ndarray
    kl: np.ndarray
    backward_passes: np.ndarray
    converged: np.ndarray
    batched_passes: int
    marginals: Marginals
    kept_reference: dict[int, str] = field(default_factory=dict)


@dataclass(frozen=True)
class KLConstrainedLQR(Config):
    """Settings of the KL-constrained LQR solver; :meth:`solve` runs it (no state is kept).

    Args:
        min_eta: smallest η tried; KL below target there means the constraint is inactive.
        max_eta: largest η tried; no PD Q_uu there is an error.
        kl_tolerance: accept |KL − target| ≤ kl_tolerance · target (relative).
        max_iterations: most batched passes per solve.
        entropy_weight: ω ≥ 0 in C̃ = (C + η C_kl)/(η + ω).
        eta_growth: factor η grows by after a non-PD Q_uu when no bracket is known yet.
    """

    min_eta: float = 1e-8
    max_eta: float = 1e16
    kl_tolerance: float = 0.1
    max_iterations: int = 40
    entropy_weight: float = 0.0
    eta_growth: float = 10.0

    def __post_init__(self) -> None:
        super().__post_init__()
        require(0.0 < self.min_eta < self.max_eta, f"KLConstrainedLQR needs 0 < min_eta < max_eta, got {self.min_eta}, {self.max_eta}")
        require(0.0 < self.kl_tolerance < 1.0, f"KLConstrainedLQR.kl_tolerance must be in (0, 1), got {self.kl_tolerance}")
        require(self.max_iterations >= 1, f"KLConstrainedLQR.max_iterations must be ≥ 1, got {self.max_iterations}")
        non_negative("KLConstrainedLQR.entropy_weight", self.entropy_weight)
        require(self.eta_growth > 1.0, f"KLConstrainedLQR.eta_growth must be > 1, got {self.eta_growth}")

    def solve(self, dynamics: Sequence[LinearGaussianDynamics], cost: Sequence[QuadraticCost],
              reference: Sequence[LinearGaussianController], kl_target: np.ndarray,
              eta_init: np.ndarray) -> TrajOptResult:
        """New controllers whose KL from ``reference`` is within tolerance of ``kl_target``.

        The dual search runs in log η per condition: bracket, then safeguarded secant
        on g(log η) = log(KL / target) (KL decreases with η), falling back to
        bisection when the secant leaves the bracket's interior. All conditions advance
        together, one batched backward + forward pass per iteration over the conditions
        still searching; converged ones keep their result and are left out of later
        passes (a pass costs about linearly in its batch size at dX=32, so slicing
        them out is cheaper than recomputing them).

        Args:
            dynamics, cost, reference: M conditions each (reference: previous controller,
                or the linearised global policy in MDGPS).
            kl_target: (M,) targets for Σ_t E[KL], > 0.
            eta_init: (M,) warm start (last iteration's η).
        A condition with no PD Q_uu even at max_eta (or none within max_iterations) keeps its
        reference controller, with the reason in ``kept_reference``: an error there would end a run
        that the next iteration's samples and models can still repair.

        Raises:
            TrajOptError: dynamics or cost with NaN/inf.
        """
        M = len(dynamics)
        if not (len(cost) == len(reference) == M):
            raise ValueError(f"got {M} dynamics, {len(cost)} costs, {len(reference)} reference controllers")
        kl_target = np.broadcast_to(np.asarray(kl_target, dtype=np.float64), (M,)).copy()
        eta_init = np.broadcast_to(np.asarray(eta_init, dtype=np.float64), (M,)).copy()
        if not (np.isfinite(kl_target).all() and (kl_target > 0).all()):
            raise ValueError(f"kl_target must be finite and > 0, got {kl_target}")
        dynamics_batch = DynamicsBatch.stack(dynamics)
        cost_batch = CostBatch.stack(cost)
        reference_batch = ControllerBatch.stack(reference)
        dX = dynamics_batch.dX
        T, dXU = cost_batch.C.shape[1], cost_batch.C.shape[2]

        # Fixed across passes: only η changes the cost.
        problem = deviation_problem(dynamics_batch, cost_batch, reference_batch)

        log_min, log_max = np.log(self.min_eta), np.log(self.max_eta)
        log_tol_low, log_tol_high = np.log1p(-self.kl_tolerance), np.log1p(self.kl_tolerance)
        edge = 1e-9  # |log η − bound| below this counts as "at the bound"
        eta_init = np.where(np.isfinite(eta_init) & (eta_init > 0), eta_init, 1.0)
        log_eta = np.clip(np.log(eta_init), log_min, log_max)
        bracket_low = np.full(M, -np.inf)    # log η with KL above target (or non-PD)
        bracket_high = np.full(M, np.inf)    # log η with KL below target
        g_low = np.full(M, np.nan)
        g_high = np.full(M, np.nan)
        prev_log_eta = np.full(M, np.nan)
        prev_g = np.full(M, np.nan)

        active = np.ones(M, dtype=bool)
        converged = np.zeros(M, dtype=bool)
        have_result = np.zeros(M, dtype=bool)
        result_feasible = np.zeros(M, dtype=bool)
        backward_passes = np.zeros(M, dtype=int)
        result_eta = np.full(M, np.nan)
        result_kl = np.full(M, np.nan)
        # Each condition's result is gathered once at the end from the pass that last stored it.
        pass_outputs: list[tuple[ControllerBatch, Marginals] | None] = []
        source_pass = np.full(M, -1)
        source_row = np.zeros(M, dtype=int)
        batched_passes = 0
        kept: dict[int, str] = {}

        for _ in range(self.max_iterations):
            if not active.any():
                break
            # A pass costs about linearly in the batch size (measured), so converged conditions are
            # left out rather than recomputed.
            index = np.flatnonzero(active)
            if index.size == M:
                sub = (problem, dynamics_batch, reference_batch)
            else:
                sub = (problem.take(index), dynamics_batch.take(index), reference_batch.take(index))
            eta = np.exp(log_eta)
            backward = deviation_backward(sub[0], eta[index], self.entropy_weight)
            with np.errstate(over="ignore", invalid="ignore"):  # failed entries may overflow; they are discarded
                marginals, pass_kl = forward_pass_and_kl(sub[1], backward.controller, sub[2])
                kl = np.full(M, np.nan)
                kl[index] = pass_kl
            batched_passes += 1
            backward_passes[index] += 1
            failed = np.zeros(M, dtype=bool)
            failed[index] = backward.failed
            ok = active & ~failed

            # Non-PD Q_uu: η was too small. Raise it (bisect if a PD upper point is known).
            at_max = log_eta >= log_max - edge
            hopeless = failed & at_max
            for i in np.flatnonzero(hopeless):
                kept[int(i)] = (f"no positive-definite Q_uu even at η={self.max_eta:g}: "
                                + _non_pd_cause(cost_batch.C[i], reference_batch.inv_cov[i], self.max_eta,
                                                dynamics_batch.F[i]))
            active &= ~hopeless
            bracket_low = np.where(failed, log_eta, bracket_low)
            g_low = np.where(failed, np.nan, g_low)
            next_failed = np.where(np.isfinite(bracket_high), 0.5 * (log_eta + bracket_high),
                                   log_eta + np.log(self.eta_growth))

            # PD: accept, or update the bracket and take a safeguarded secant step.
            with np.errstate(invalid="ignore"):
                g = np.log(np.maximum(kl, 1e-300) / kl_target)
            within = ok & (g >= log_tol_low) & (g <= log_tol_high)
            inactive = ok & (g < log_tol_low) & (log_eta <= log_min + edge)
            saturated = ok & (g > log_tol_high) & at_max  # cannot move closer to the reference
            done = within | inactive | saturated
            feasible = ok & (g <= log_tol_high)
            store = ok & (~have_result | feasible | ~result_feasible)
            source_pass[index[store[index]]] = len(pass_outputs)
            source_row[index[store[index]]] = np.flatnonzero(store[index])
            pass_outputs.append((backward.controller, marginals))
            for p in range(len(pass_outputs)):  # release the passes no condition's result is in
                if p not in source_pass:
                    pass_outputs[p] = None
            result_eta = np.where(store, eta, result_eta)
            result_kl = np.where(store, kl, result_kl)
            result_feasible = np.where(store, feasible, result_feasible)
            have_result |= store
            converged |= within | inactive
            active &= ~done

            too_big = ok & (g > 0)
            too_small = ok & (g <= 0)
            bracket_low = np.where(too_big, log_eta, bracket_low)
            g_low = np.where(too_big, g, g_low)
            bracket_high = np.where(too_small, log_eta, bracket_high)
            g_high = np.where(too_small, g, g_high)
            next_ok = self._secant_step(log_eta, g, prev_log_eta, prev_g, bracket_low, bracket_high, g_low, g_high)
            prev_log_eta = np.where(ok, log_eta, np.where(failed, np.nan, prev_log_eta))
            prev_g = np.where(ok, g, np.where(failed, np.nan, prev_g))

            next_log_eta = np.where(failed, next_failed, np.where(ok, next_ok, log_eta))
            log_eta = np.where(active, np.clip(next_log_eta, log_min, log_max), log_eta)

        for i in np.flatnonzero(~have_result):
            kept.setdefault(int(i), f"no positive-definite Q_uu within {self.max_iterations} passes (last "
                                    f"η={np.exp(log_eta[i]):g}); raise max_iterations or eta_growth")
        result_controller = _empty_like_batch(reference_batch)
        result_marginals = Marginals(mean=np.empty((M, T, dXU)), cov=np.empty((M, T, dXU, dXU)), dX=dX)
        for p in np.unique(source_pass[have_result]):
            rows = np.flatnonzero(have_result & (source_pass == p))
            _scatter(result_controller, result_marginals, *pass_outputs[p], rows, source_row[rows])
        if kept:
            # The reference itself: KL 0, so the bound holds whatever the models say.
            rows = np.array(sorted(kept))
            with np.errstate(over="ignore", invalid="ignore"):  # the models may be what failed
                marginals = forward_pass(dynamics_batch.take(rows), reference_batch.take(rows))
            _scatter(result_controller, result_marginals, reference_batch.take(rows), marginals, rows,
                     np.arange(rows.size))
            result_eta[rows], result_kl[rows], converged[rows] = self.max_eta, 0.0, False
        return TrajOptResult(controllers=result_controller.to_controllers(), eta=result_eta, kl=result_kl,
                             backward_passes=backward_passes, converged=converged,
                             batched_passes=batched_passes, marginals=result_marginals, kept_reference=kept)

    @staticmethod
    def _secant_step(x, g, prev_x, prev_g, low, high, g_low, g_high) -> np.ndarray:
        """Next log η for each condition from the latest point (x, g) and the bracket [low, high].

        Secant through the last two points (slope clipped to be negative); without a
        second point, slope −2. Inside a bracket a secant landing outside its middle
        98 % (or a slope from unusable points) becomes a bisection; outside a bracket
        the step is capped at ±log(1e4).
        """
        with np.errstate(divide="ignore", invalid="ignore"):
            slope = (g - prev_g) / (x - prev_x)
        slope = np.where(np.isfinite(slope), slope, _DEFAULT_LOG_SLOPE)
        slope = np.clip(slope, -8.0, -0.05)
        step = np.clip(-g / slope, -_MAX_LOG_STEP, _MAX_LOG_STEP)
        candidate = x + step
        bracketed = np.isfinite(low) & np.isfinite(high)
        with np.errstate(invalid="ignore"):
            width = high - low
            # Regula falsi through the bracket's ends where both have KL values.
            falsi = low - g_low * width / (g_high - g_low)
        candidate = np.where(bracketed & np.isfinite(falsi) & ~np.isfinite(prev_g), falsi, candidate)
        margin = 0.01 * np.where(bracketed, width, 0.0)
        inside = (candidate > low + margin) & (candidate < high - margin)
        return np.where(bracketed & ~inside, 0.5 * (low + high), candidate)


def _non_pd_cause(C: np.ndarray, kl_precision: np.ndarray, eta: float, F: np.ndarray) -> str:
    """Why Q_uu = C_uu + η P̄ + F_uᵀ V F_u had no Cholesky factor at η (only on the failure path).

    Args:
        C: (T, dX+dU, dX+dU), the condition's cost.
        kl_precision: (T, dU, dU), the reference's P̄.
        eta: the η that failed.
        F: (T, dX, dX+dU), the condition's dynamics.
    """
    dX = F.shape[1]
    own = C[:, dX:, dX:] + eta * kl_precision
    if (np.linalg.eigvalsh(0.5 * (own + np.swapaxes(own, -1, -2)))[:, 0] <= 0).any():
        return "the cost's Hessian in u is too indefinite for the KL term to fix"
    growth = np.abs(np.linalg.eigvals(F[:-1, :, :dX])).max(axis=-1)
    return ("the cost and the KL term are positive definite in u, so the value function carried back through "
            f"the fitted dynamics overflowed or is indefinite (their state transition grows up to ×{growth.max():.3g} "
            "per step); refit them with a stronger prior (dynamics.strength, dynamics.regularization)")


def _empty_like_batch(controller: ControllerBatch) -> ControllerBatch:
    return ControllerBatch(K=np.empty_like(controller.K), k=np.empty_like(controller.k),
                           cov=np.empty_like(controller.cov), inv_cov=np.empty_like(controller.inv_cov),
                           logdet_cov=np.empty_like(controller.logdet_cov))


def _scatter(controller_out: ControllerBatch, marginals_out: Marginals, controller: ControllerBatch,
             marginals: Marginals, rows: np.ndarray, positions: np.ndarray) -> None:
    """Write entries ``positions`` of a pass's outputs into rows ``rows`` of the results."""
    for name in ("K", "k", "cov", "inv_cov", "logdet_cov"):
        getattr(controller_out, name)[rows] = getattr(controller, name)[positions]
    marginals_out.mean[rows] = marginals.mean[positions]
    marginals_out.cov[rows] = marginals.cov[positions]
