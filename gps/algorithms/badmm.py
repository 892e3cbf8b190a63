"""BADMM guided policy search (Levine, Finn, Darrell & Abbeel, JMLR 2016, §4 and Appendix).

The constraint "policy and local controller take the same actions" is enforced by Bregman ADMM.
Per condition i and time step t there is a dual variable λ_t ∈ R^dU on the mismatch of the mean
actions, and per condition one penalty weight ν > 0 on a KL divergence between the two. The
Lagrangian is

    Σ_t E_p[l(x_t, u_t)] + λ_tᵀ (E_π[u_t] − E_p[u_t]) + ν · KL_t,

and each iteration, after fitting dynamics and costs, alternates ``inner_iterations`` times:

(a) C-step — per condition, KL-constrained LQR against the *previous* (sampled) controller, the
    trust region KL(p ‖ p_prev) ≤ ε as in TrajOpt, on the augmented cost
        l(x, u) + ν · (−log π̄_i(u | x)) − λ_tᵀ u,
    π̄_i the global policy linearised around condition i's samples (:func:`augmented_cost`), with
    the shared solver's entropy weight ω = ν: together E[l − λᵀu] + ν KL(p ‖ π̄) + η KL(p ‖ p_prev),
    BADMM's C-step exactly. (The solver's ω is one scalar per solve; a ν_t that varied with t would
    leave the entropy part of ν_t KL wrong at every step where ν_t ≠ ω — measured on the reach with
    ω = mean_t ν_t, the controllers' covariances grew ~8× at the early steps, where ν_t ≪ ω, and the
    policy's per-step covariance followed them. Hence one ν per condition.)
(b) S-step — fit π_θ to the new controllers. The policy's part of the Lagrangian is
    Σ_t λ_tᵀ E_π[u_t] + ν KL(π ‖ p); for a Gaussian π with mean μ_θ(x) its mean terms are
    0.5 ν (μ_θ − μ_p + P⁻¹λ_t/ν)ᵀ P (μ_θ − μ_p + P⁻¹λ_t/ν) + const, P = Σ_p⁻¹, so the regression
    target is μ_p(x) − Σ_p λ_t / ν with precision ν P. ν P is passed to the trainer as precision P
    and per-row weight ν (the trainer sets the policy's per-step covariance Σ_π,t from the
    precisions, which must stay the controllers' own, not ν-scaled).
(c) re-linearise π̄ and take a dual step on λ, with the expectations under the new controller's
    state marginals μ_x,t (from the C-step's forward pass):
        λ_t ← λ_t + α ν P_t (E_π̄[u_t] − E_p[u_t]),   E_π̄[u_t] = K̄_t μ_x,t + k̄_t, E_p[u_t] = K_t μ_x,t + k_t,
    α = ``dual_step``. P_t (the controller's precision, as in Berkeley GPS ``_policy_dual_step``) makes
    λ a cost per unit action, so the S-step's target shift Σ_p λ/ν is in action units.

The policy's covariance is time-varying (Σ_π,t, the inverse of the controllers' mean precision at
step t), so π̄_i's covariance Σ̄_t = residual_t + Σ_π,t follows the controllers' and the covariance
part of KL(p ‖ π̄) is small (≤ 0.1 nat per step on the reach, against 4–5 with one stationary Σ_π):
the KL measures how far the policy's actions are from the controller's, and the ν schedule can aim
at it (``kl_policy_mean`` in the metrics is the KL without its covariance part, for comparison).

After the inner loop the penalty weights follow a schedule: per condition, ν is multiplied by
``policy_weight_growth`` where the policy–controller KL per step (``trajectory_kl`` of the controller
against the re-linearised policy, under the controller's marginals, averaged over t) is above
``kl_policy_target × kl_policy_band`` and divided by it where below ``kl_policy_target / kl_policy_band``,
clipped to [min_policy_weight, max_policy_weight].

The step multiplier (the trust region's size) is adapted per condition as in TrajOpt, from the task
cost's predicted versus actual improvement of the sampled controllers (Laplace estimates).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from gps.algorithms.base import IterationReport
from gps.algorithms.checkpoint import stored_array
from gps.algorithms.global_policy import (GlobalPolicyAlgorithm, GlobalPolicyConfig, controller_targets,
                                          row_time_steps, stream_seed)
from gps.algorithms.local_controllers import (LastCStep, LocalControllerConfig, LocalControllerState,
                                              cstep_metrics)
from gps.checks import non_negative, positive, require
from gps.config import Config
from gps.controllers.linear_gaussian import LinearGaussianController
from gps.costs.base import QuadraticCost
from gps.dynamics.mixture_prior import NormalisedMixture
from gps.errors import UserError
from gps.policy_opt.linearization import PolicyLinearizationConfig
from gps.policy_opt.policy import GlobalPolicy, PolicyInputs
from gps.policy_opt.trainer import PolicyTrainer, PredictionData, SStepResult
from gps.samples import SampleBatch
from gps.timing import timed
from gps.traj_opt.batch import ControllerBatch
from gps.traj_opt.forward import Marginals
from gps.traj_opt.kl import trajectory_kl
from gps.traj_opt.lqr import kl_cost


@dataclass(frozen=True)
class BADMMConfig(Config):
    """Settings of BADMM.

    Args:
        local: the local controllers: dynamics prior, LQR (the trust region to the previous controller),
            step size, initial controllers, η and step multiplier at the first C-step.
        policy: the global policy network and its S-step (``sstep.iterations`` per inner iteration).
        policy_linearization: the GMM prior and regression that linearise the policy.
        sample_on_policy: after the first iteration, sample from the global policy instead of the
            local controllers.
        inner_iterations: C-step / S-step / dual-step alternations per iteration.
        initial_policy_weight: ν at the start, for every condition.
        policy_weight_growth: factor (> 1) ν is multiplied or divided by once per iteration.
        min_policy_weight, max_policy_weight: bounds of ν (min > 0: ν weights the S-step rows).
        kl_policy_target: the policy–controller KL per step (nats, averaged over t) the ν schedule aims at.
        dual_step: α in λ_t ← λ_t + α ν P_t (E_π̄[u_t] − E_p[u_t]).
        kl_policy_band: dead band (≥ 1) of the ν schedule: ν grows where the KL is above
            ``kl_policy_target × band``, shrinks where below ``kl_policy_target / band``, else is kept.
        final_sstep_iterations: gradient steps of the last inner iteration's S-step (the policy the
            iteration hands on); None: ``policy.sstep.iterations`` like the others.
        max_weight_ratio: S-step row weights ν, scaled to median 1, are clipped at this (Berkeley
            GPS ``policy_opt``: at most twice the robust median); None: no clipping.
    """

    local: LocalControllerConfig = field(default_factory=LocalControllerConfig)
    policy: GlobalPolicyConfig = field(default_factory=GlobalPolicyConfig)
    policy_linearization: PolicyLinearizationConfig = field(default_factory=PolicyLinearizationConfig)
    sample_on_policy: bool = False
    inner_iterations: int = 4
    initial_policy_weight: float = 0.01
    policy_weight_growth: float = 2.0
    min_policy_weight: float = 1e-4
    max_policy_weight: float = 1e3
    kl_policy_target: float = 0.5
    dual_step: float = 0.1
    kl_policy_band: float = 1.0
    final_sstep_iterations: int | None = None
    max_weight_ratio: float | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("inner_iterations", "min_policy_weight", "kl_policy_target"):
            positive(f"BADMMConfig.{name}", getattr(self, name))
        non_negative("BADMMConfig.dual_step", self.dual_step)
        non_negative("BADMMConfig.final_sstep_iterations", self.final_sstep_iterations)
        require(self.kl_policy_band >= 1, f"BADMMConfig.kl_policy_band must be ≥ 1, got {self.kl_policy_band!r}")
        require(self.max_weight_ratio is None or self.max_weight_ratio >= 1,
                f"BADMMConfig.max_weight_ratio must be None or ≥ 1, got {self.max_weight_ratio!r}")
        require(self.policy_weight_growth > 1,
                f"BADMMConfig.policy_weight_growth must be > 1, got {self.policy_weight_growth}")
        require(self.min_policy_weight <= self.initial_policy_weight <= self.max_policy_weight,
                f"need min_policy_weight ≤ initial_policy_weight ≤ max_policy_weight, got "
                f"{self.min_policy_weight}, {self.initial_policy_weight}, {self.max_policy_weight}")


@dataclass(frozen=True)
class BADMMState:
    """The algorithm's state between iterations.

    Args:
        local: the local controllers from the last C-step (sampled unless on-policy), one step
            multiplier per condition; ``local.last.reference`` holds the controllers that C-step's
            trust region was measured from (those sampled the iteration before).
        policy: the global policy (its weights are updated in place by each S-step).
        dual: λ, (M, T, dU), the multipliers on E_π[u_t] − E_p[u_t].
        policy_weight: ν, (M,), the BADMM penalty weight of each condition.
        policy_prior: the mixture over [x; μ_θ] from the last linearisation; None before it.
    """

    local: LocalControllerState
    policy: GlobalPolicy
    dual: np.ndarray
    policy_weight: np.ndarray
    policy_prior: NormalisedMixture | None = None


# -- the pieces, as functions ------------------------------------------------------------------------------


def policy_quadratic_cost(linearization: LinearGaussianController) -> QuadraticCost:
    """−log π̄(u | x) as a :class:`QuadraticCost` in z = [x; u], dropping the log-det constant.

    0.5 (u − K̄x − k̄)ᵀ P̄ (u − K̄x − k̄): the homogeneous form of :func:`gps.traj_opt.lqr.kl_cost`
    (layout [x; 1; u]) with its "1" row and column moved into c and const.

    Returns:
        C (T, dX+dU, dX+dU), c (T, dX+dU), const (T,).
    """
    homogeneous = kl_cost(ControllerBatch.stack([linearization]))[0]  # (T, dX+1+dU, dX+1+dU)
    dX = linearization.dX
    keep = np.r_[0:dX, dX + 1:homogeneous.shape[-1]]
    C = homogeneous[:, keep][:, :, keep]
    c = homogeneous[:, keep, dX]
    const = 0.5 * homogeneous[:, dX, dX]
    return QuadraticCost(C=0.5 * (C + np.swapaxes(C, -1, -2)), c=c, const=const)


def augmented_cost(task_cost: QuadraticCost, linearization: LinearGaussianController, policy_weight: float,
                   dual: np.ndarray) -> QuadraticCost:
    """The C-step's cost l(x, u) + ν (−log π̄(u | x)) − λ_tᵀ u for one condition.

    Args:
        task_cost: the task's quadratic cost, C (T, dX+dU, dX+dU).
        linearization: π̄, K̄ (T, dU, dX).
        policy_weight: ν ≥ 0, the condition's penalty weight.
        dual: λ, (T, dU).
    """
    policy_cost = policy_quadratic_cost(linearization)
    weight = float(policy_weight)
    dU = linearization.dU
    c = task_cost.c + weight * policy_cost.c
    c[:, -dU:] -= dual
    return QuadraticCost(C=task_cost.C + weight * policy_cost.C, c=c, const=task_cost.const + weight * policy_cost.const)


def action_mismatch(samples: Sequence[SampleBatch], controllers: Sequence[LinearGaussianController],
                    policy_mean: np.ndarray) -> np.ndarray:
    """E_π[u_t] − E_p[u_t] per condition and step, averaged over the sampled states: (M, T, dU).

    Args:
        samples: M batches of N_i samples, X (N_i, T, dX).
        controllers: M controllers p.
        policy_mean: μ_θ(o) at every sampled (n, t), (num, dU), rows in the order of :func:`policy_inputs`.
    """
    mismatch, start = [], 0
    for batch, controller in zip(samples, controllers):
        rows = batch.N * batch.T
        policy_action = policy_mean[start:start + rows].reshape(batch.N, batch.T, -1)
        controller_action = np.einsum("tux,ntx->ntu", controller.K, batch.X) + controller.k[None]
        mismatch.append((policy_action - controller_action).mean(axis=0))
        start += rows
    return np.stack(mismatch)


def dual_step(dual: np.ndarray, policy_weight: np.ndarray, precision: np.ndarray, mismatch: np.ndarray,
              step: float) -> np.ndarray:
    """λ_t + α ν P_t (E_π[u_t] − E_p[u_t]).

    Args:
        dual: λ, (M, T, dU).
        policy_weight: ν, (M,).
        precision: the controllers' P_t = Σ_t⁻¹, (M, T, dU, dU).
        mismatch: E_π[u_t] − E_p[u_t], (M, T, dU), from :func:`action_mismatch`.
        step: α ≥ 0.
    Returns:
        The new λ, (M, T, dU).
    """
    return dual + step * policy_weight[:, None, None] * np.einsum("mtuv,mtv->mtu", precision, mismatch)


def scheduled_policy_weight(policy_weight: np.ndarray, kl_policy: np.ndarray, config: BADMMConfig) -> np.ndarray:
    """ν (M,) × growth where the KL per step (M,) is above ``kl_policy_target × kl_policy_band``, ÷ growth
    where at or below ``kl_policy_target / kl_policy_band``, unchanged between; clipped to the bounds."""
    growth, band = config.policy_weight_growth, config.kl_policy_band
    upper, lower = config.kl_policy_target * band, config.kl_policy_target / band
    factor = np.where(kl_policy > upper, growth, np.where(kl_policy <= lower, 1.0 / growth, 1.0))
    return np.clip(policy_weight * factor, config.min_policy_weight, config.max_policy_weight)


def covariance_kl(controller: ControllerBatch, reference: ControllerBatch) -> np.ndarray:
    """The covariance part of KL(p(u|x) ‖ p̄(u|x)) per step, (B, T):
    0.5 [log det Σ̄ − log det Σ − dU + tr(Σ̄⁻¹ Σ)] (≥ 0; zero iff Σ = Σ̄)."""
    dU = controller.K.shape[2]
    return 0.5 * (reference.logdet_cov - controller.logdet_cov - dU
                  + (reference.inv_cov * controller.cov).sum(axis=(-1, -2)))


def dual_targets(samples: Sequence[SampleBatch], controllers: Sequence[LinearGaussianController], dual: np.ndarray,
                 policy_weight: np.ndarray, max_weight_ratio: float | None = None):
    """The S-step targets μ_p(x) − Σ_p λ_t / ν, precisions P_t and row weights ν.

    Args:
        samples: M batches of N_i samples.
        controllers: M controllers p.
        dual: λ, (M, T, dU).
        policy_weight: ν, (M,).
        max_weight_ratio: if given, the row weights are scaled to median 1 and clipped at this
            (Berkeley GPS ``policy_opt``: ``min(w, 2 median)``); the target shift keeps the true ν.
    Returns:
        mean (num, dU), precision (num, dU, dU), weight (num,), rows in the order of :func:`policy_inputs`.
    """
    mean, precision = controller_targets(list(samples), tuple(controllers))
    shifts, weights = [], []
    for m, (batch, controller) in enumerate(zip(samples, controllers)):
        # (T, dU) per condition, repeated over its N samples.
        shift = np.einsum("tuv,tv->tu", controller.cov, dual[m]) / policy_weight[m]
        shifts.append(np.broadcast_to(shift[None], (batch.N,) + shift.shape).reshape(-1, shift.shape[-1]))
        weights.append(np.full(batch.N * batch.T, policy_weight[m]))
    weights = np.concatenate(weights)
    if max_weight_ratio is not None:
        weights = np.minimum(weights / np.median(weights), max_weight_ratio)
    return mean - np.concatenate(shifts), precision, weights


@dataclass(frozen=True)
class _PolicyRows:
    """What every S-step of one iteration regresses the policy on: the rows' inputs and time steps
    (:func:`policy_inputs` order), the predictor's targets, and the first of the iteration's
    minibatch streams (the catch-up S-step's; inner iteration i's is ``first_stream + 1 + i``)."""

    policy: GlobalPolicy
    inputs: PolicyInputs
    time_steps: np.ndarray
    prediction: PredictionData | None
    first_stream: int

    def train(self, trainer: PolicyTrainer, mean: np.ndarray, precision: np.ndarray,
              weights: np.ndarray | None = None, stream: int = 0) -> SStepResult:
        """One S-step onto ``mean`` (num, dU) with ``precision`` (num, dU, dU) and ``weights`` (num,)."""
        return trainer.train(self.policy, self.inputs, mean, precision, self.time_steps, weights,
                             iteration=self.first_stream + stream, prediction=self.prediction)


@dataclass(frozen=True)
class _CSteps:
    """One C-step of every condition: the new controllers, their η, KL from the previous ones, state
    marginals, backward passes, and the conditions that kept their reference controller (why)."""

    controllers: tuple[LinearGaussianController, ...]
    kept_reference: dict[int, str]
    eta: np.ndarray
    kl: np.ndarray
    marginals: Marginals
    backward_passes: np.ndarray


@dataclass(frozen=True)
class _InnerResult:
    """The inner iterations' outcome: the last C-steps, backward passes and kept references over all
    of them, the last S-step, the updated λ, and the final controllers and policy linearisations."""

    csteps: _CSteps
    backward_passes: np.ndarray
    kept_reference: dict[int, str]
    sstep: SStepResult
    dual: np.ndarray
    controllers: ControllerBatch
    linearizations: ControllerBatch


class BADMM(GlobalPolicyAlgorithm):
    """BADMM guided policy search with the shared iteration interface of ``TrajOpt`` and ``MDGPS``."""

    name = "badmm"
    config_class = BADMMConfig

    def initial_state(self) -> BADMMState:
        M, agent = self.n_conditions, self.task.agent
        policy = self.new_policy()
        return BADMMState(local=self.local.initial_state(), policy=policy, dual=np.zeros((M, agent.T, agent.dU)),
                          policy_weight=np.full(M, self.config.initial_policy_weight))

    def iterate(self, state: BADMMState, samples: list[SampleBatch], iteration: int,
                seed: int) -> tuple[BADMMState, IterationReport]:
        config, local = self.config, state.local
        seconds = {"dynamics": 0.0, "cost": 0.0, "policy_fit": 0.0, "cstep": 0.0, "sstep": 0.0}
        models = self.local.fit(local, samples, seed, iteration, seconds, sampled=self.sampled_controllers(state))
        dynamics, costs = models.fit.dynamics, models.costs

        policy, trainer = state.policy, PolicyTrainer(config.policy.sstep)
        rows = _PolicyRows(policy, self.policy_rows(policy, samples), row_time_steps(samples),
                           self.prediction_data(samples, seed), (config.inner_iterations + 1) * iteration)
        if not policy.normalization_fitted:
            # The first iteration catches the untrained policy up with the initial controllers (λ = 0).
            with timed(seconds, "sstep"):
                mean, precision = controller_targets(samples, local.controllers)
                rows.train(trainer, mean, precision)

        with timed(seconds, "policy_fit"):
            policy_prior, linearizations = self.linearize(policy, rows.inputs, samples, state.policy_prior,
                                                          stream_seed(seed, iteration, 2))

        # Per condition, as TrajOpt: the task cost's predicted versus actual improvement of the
        # controllers sampled this iteration over those sampled the iteration before.
        step_mult = local.step_mult
        if local.last is not None:
            step_mult = self.local.adapted_step_mult(local, dynamics, costs)
        targets = self.local.kl_targets(step_mult)

        inner = self.inner_loop(state, samples, dynamics, costs, rows, trainer, policy_prior, linearizations,
                                targets, seconds)
        return self.iteration_result(state, models, step_mult, targets, policy_prior, inner, seconds)

    def inner_loop(self, state: BADMMState, samples: list[SampleBatch], dynamics, costs, rows: _PolicyRows,
                   trainer: PolicyTrainer, policy_prior, linearizations, targets: np.ndarray,
                   seconds: dict[str, float]) -> _InnerResult:
        """``inner_iterations`` rounds of C-step, S-step and dual step from ``state``'s λ and η, the
        global policy linearised at ``linearizations`` (one per condition) and trained in place."""
        config, local = self.config, state.local
        dual, policy_weight, eta = state.dual, state.policy_weight, local.eta
        backward_passes = np.zeros(self.n_conditions, dtype=int)
        kept_reference: dict[int, str] = {}
        for inner in range(config.inner_iterations):
            with timed(seconds, "cstep"):
                csteps = self.csteps(dynamics, costs, linearizations, local.controllers, targets, eta, dual,
                                     policy_weight)
                controllers, eta = csteps.controllers, csteps.eta
                kept_reference.update(csteps.kept_reference)
                backward_passes += csteps.backward_passes

            with timed(seconds, "sstep"):
                mean, precision, weights = dual_targets(samples, controllers, dual, policy_weight,
                                                        config.max_weight_ratio)
                inner_trainer = trainer
                if inner == config.inner_iterations - 1 and config.final_sstep_iterations is not None:
                    inner_trainer = PolicyTrainer(dataclasses.replace(config.policy.sstep,
                                                                      iterations=config.final_sstep_iterations))
                sstep = rows.train(inner_trainer, mean, precision, weights, stream=1 + inner)

            with timed(seconds, "policy_fit"):
                policy_mean = rows.policy.mean_actions(rows.inputs)
                _, linearizations = self.linearize(rows.policy, rows.inputs, samples, policy_prior, None, policy_mean)
                controller_batch = ControllerBatch.stack(controllers)
                linearization_batch = ControllerBatch.stack(linearizations)
                dual = dual_step(dual, policy_weight, controller_batch.inv_cov,
                                 action_mismatch(samples, controllers, policy_mean), config.dual_step)
        return _InnerResult(csteps=csteps, backward_passes=backward_passes, kept_reference=kept_reference,
                            sstep=sstep, dual=dual, controllers=controller_batch, linearizations=linearization_batch)

    def csteps(self, dynamics, costs, linearizations, previous, targets: np.ndarray, eta: np.ndarray,
               dual: np.ndarray, policy_weight: np.ndarray) -> _CSteps:
        """Every condition's C-step (:meth:`cstep`) on its augmented cost, from the controllers ``previous``."""
        augmented = [augmented_cost(cost, linearization, weight, multiplier)
                     for cost, linearization, weight, multiplier in zip(costs, linearizations, policy_weight, dual)]
        results = [self.cstep(dynamics[m], augmented[m], previous[m], targets[m], eta[m], policy_weight[m])
                   for m in range(self.n_conditions)]
        return _CSteps(
            controllers=tuple(result.controllers[0] for result in results),
            kept_reference={m: reason for m, result in enumerate(results) for reason in result.kept_reference.values()},
            eta=np.concatenate([result.eta for result in results]),
            kl=np.concatenate([result.kl for result in results]),
            marginals=Marginals(mean=np.concatenate([result.marginals.mean for result in results]),
                                cov=np.concatenate([result.marginals.cov for result in results]),
                                dX=results[0].marginals.dX),
            backward_passes=np.concatenate([result.backward_passes for result in results]))

    def iteration_result(self, state: BADMMState, models, step_mult: np.ndarray, targets: np.ndarray,
                         policy_prior, inner: _InnerResult,
                         seconds: dict[str, float]) -> tuple[BADMMState, IterationReport]:
        """The next state (ν by its schedule) and the iteration's report, after the inner iterations."""
        local, csteps, policy_weight = state.local, inner.csteps, state.policy_weight
        # How far the trained policy is from the final controllers, per step, under their marginals.
        kl_policy = trajectory_kl(csteps.marginals, inner.controllers, inner.linearizations, per_step=True)
        kl_policy_mean = np.maximum(kl_policy - covariance_kl(inner.controllers, inner.linearizations), 0.0)
        new_policy_weight = scheduled_policy_weight(policy_weight, kl_policy.mean(axis=1), self.config)

        new_state = BADMMState(
            local=LocalControllerState(controllers=csteps.controllers, eta=csteps.eta, step_mult=step_mult,
                                       priors=models.fit.priors,
                                       last=LastCStep(reference=local.controllers, dynamics=models.fit.dynamics,
                                                      costs=models.costs)),
            policy=state.policy, dual=inner.dual, policy_weight=new_policy_weight, policy_prior=policy_prior)
        metrics = {**cstep_metrics(models.fit, csteps.kl, targets, csteps.eta, step_mult, inner.backward_passes,
                                   inner.kept_reference),
                   "policy_loss": float(inner.sstep.final_loss), "kl_policy": kl_policy.sum(axis=1).tolist(),
                   "kl_policy_mean": kl_policy_mean.sum(axis=1).tolist(), "policy_weight": policy_weight.tolist()}
        return new_state, IterationReport(sample_cost=models.sample_cost, metrics=metrics, seconds=seconds)

    def cstep(self, dynamics, cost: QuadraticCost, previous: LinearGaussianController, kl_target: float,
              eta: float, policy_weight: float):
        """One condition's C-step: the shared solver with entropy weight ω = ν.

        The solver minimises E[C] + η KL(p ‖ p_prev) − ω H(p); with the augmented cost and ω = ν this is
        E[l − λᵀu] + ν KL(p ‖ π̄) + η KL(p ‖ p_prev), BADMM's C-step (ω is one scalar per solve, hence
        one solve per condition).
        """
        solver = dataclasses.replace(self.config.local.lqr, entropy_weight=float(policy_weight))
        return solver.solve([dynamics], [cost], [previous], np.array([kl_target]), np.array([eta]))

    # -- checkpoints -------------------------------------------------------------------------------------

    def save_checkpoint(self, state: BADMMState, folder: Path) -> None:
        self.save_common(state, folder, {"dual": state.dual, "policy_weight": state.policy_weight}, {})

    def load_checkpoint(self, folder: Path) -> BADMMState:
        arrays, _, fields = self.load_common(folder)
        M, agent = self.n_conditions, self.task.agent
        policy_weight = stored_array(arrays, "policy_weight", (M,))
        if not (policy_weight > 0).all():
            raise UserError("checkpoint array 'policy_weight' has entries ≤ 0")
        return BADMMState(**fields, dual=stored_array(arrays, "dual", (M, agent.T, agent.dU)), policy_weight=policy_weight)
