"""PILQR (Chebotar et al., ICML 2017): an LQR step on the fitted model for the cost it predicts, and a
PI² correction on the residual it misses, so that the local controllers stay right where the model
is wrong.

Each iteration, per condition:

1. Fit dynamics and expand the cost (the local-controller layer), and replay every sample through the
   fitted model with its own noise (:func:`gps.traj_opt.predicted_costs.predicted_step_costs`): the
   residual r_it = l_it − l̂_it is what the model gets wrong about the sample.
2. Step split (the reference's ``res_percent`` rule): the residual's share of the sampled cost,
   mean_i Σ_t |r_it| / mean_i Σ_t |l_it|, halves the LQR's step multiplier above
   ``decrease_above`` and doubles it below ``increase_below`` (within the step-size bounds): the
   worse the model, the less of the update it is trusted with.
   A step whose samples came out significantly worse than its reference's (TrajOpt's test:
   ``local.step_size.max_cost_increase`` of the cost and ``rejection_z`` standard errors;
   ``reject_worse_steps``) is rejected instead: the condition goes back to that reference
   controller, which is sampled again, with the multiplier scaled by ``min_ratio``. Without it a
   condition whose residual rule has taken the LQR step to its floor is left to PI² on a handful of
   samples, and nothing stops the cost from drifting up.
3. LQR: the KL-constrained C-step from the sampled controller (bound base_kl_step · step_mult · T).
4. PI² on the residual: the sampled open-loop terms of the LQR controller, k̃_t + L̃_t ε_it (the LQR
   controller's own reading of the samples' noise, the reference's ``use_lqr_actions``), weighted by
   softmax(−R_it / η_t) with R the residual's cost-to-go, re-estimate k and Σ; K is the LQR's. The
   temperature η_t is the PI² dual's for the full cost-to-go (as in the reference) — a residual that
   varies little between samples then moves k little — but never below the residual's own, so that
   the residual weights, too, are within the one bound ``pi2.kl_bound`` of uniform.

The combined step's KL from the sampled controller under the model (``kl_total``) is recorded next to
the LQR's (``kl``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from gps.algorithms.base import IterationReport
from gps.algorithms.local_algorithm import ControllersState, LocalControllerAlgorithm
from gps.algorithms.local_controllers import (LastCStep, LocalControllerConfig,
                                              LocalControllerState, LocalModels, cstep_metrics)
from gps.algorithms.pi2 import pi2_metrics
from gps.algorithms.traj_opt import ReferenceSamples, kept_reference_samples
from gps.checks import one_of, require
from gps.config import Config
from gps.controllers.linear_gaussian import LinearGaussianController
from gps.dynamics.linear_gaussian import LinearGaussianDynamics
from gps.samples import SampleBatch
from gps.traj_opt.batch import ControllerBatch, DynamicsBatch
from gps.traj_opt.forward import forward_pass
from gps.traj_opt.kl import trajectory_kl
from gps.traj_opt.path_integral import (PathIntegralConfig, PathIntegralResult, costs_to_go, open_loop_samples,
                                        pi2_update, temperatures)
from gps.traj_opt.predicted_costs import predicted_step_costs, residual_share
from gps.traj_opt.step_size import StepSizeConfig, rejected_step_mult

STEP_RULES = ("residual", "constant")


@dataclass(frozen=True)
class ResidualStepConfig(Config):
    """How the LQR's step multiplier follows the residual's share of the cost (the reference's
    ``step_rule_res_ratio_dec`` / ``_inc``).

    Args:
        rule: ``"residual"``: adapt by the share; ``"constant"``: keep the multiplier.
        decrease_above: share above which the multiplier is divided by ``factor``.
        increase_below: share below which it is multiplied by ``factor``.
        factor: > 1.
    """

    rule: str = "residual"
    decrease_above: float = 0.2
    increase_below: float = 0.05
    factor: float = 2.0

    def __post_init__(self) -> None:
        super().__post_init__()
        one_of("ResidualStepConfig.rule", self.rule, STEP_RULES)
        require(0 <= self.increase_below <= self.decrease_above,
                f"need 0 ≤ increase_below ≤ decrease_above, got {self.increase_below}, {self.decrease_above}")
        require(self.factor > 1, f"ResidualStepConfig.factor must be > 1, got {self.factor}")


def residual_step_mult(step_mult: np.ndarray, shares: np.ndarray, config: ResidualStepConfig,
                       bounds: StepSizeConfig) -> np.ndarray:
    """(M,) the next multipliers: divided by ``factor`` where the residual share is above
    ``decrease_above``, multiplied where below ``increase_below``, within [min_step_mult, max_step_mult]."""
    step_mult = np.asarray(step_mult, dtype=np.float64)
    if config.rule == "constant":
        return step_mult.copy()
    change = np.where(shares > config.decrease_above, 1.0 / config.factor,
                      np.where(shares < config.increase_below, config.factor, 1.0))
    return np.clip(change * step_mult, bounds.min_step_mult, bounds.max_step_mult)


@dataclass(frozen=True)
class PILQRConfig(Config):
    """Settings of PILQR.

    Args:
        local: the local controllers: dynamics prior, LQR, step-size bounds, initial controllers.
        pi2: the PI² correction: the KL bound on its weights, the covariance rule.
        step: how the LQR's step follows the residual.
        reject_worse_steps: go back to the reference controller where the last step's samples got
            significantly worse (see the module docstring).
    """

    local: LocalControllerConfig = field(default_factory=LocalControllerConfig)
    pi2: PathIntegralConfig = field(default_factory=PathIntegralConfig)
    step: ResidualStepConfig = field(default_factory=ResidualStepConfig)
    reject_worse_steps: bool = True


# -- the pieces PILQR and PILQR-MDGPS share ----------------------------------------------------------------------


def sample_residuals(models: LocalModels, sampled: Sequence[LinearGaussianController],
                     samples: Sequence[SampleBatch]) -> tuple[list[np.ndarray], np.ndarray]:
    """Per condition the residual (N, T) of each sample's cost over the model's prediction along it,
    and (M,) the residual's share of the cost (:func:`gps.traj_opt.predicted_costs.residual_share`)."""
    residuals = [costs - predicted_step_costs(dynamics, controller, cost, batch.X[:, 0], batch.noise)
                 for costs, dynamics, controller, cost, batch
                 in zip(models.step_costs, models.fit.dynamics, sampled, models.costs, samples)]
    shares = np.array([residual_share(costs, residual) for costs, residual in zip(models.step_costs, residuals)])
    return residuals, shares


def residual_correction(lqr: Sequence[LinearGaussianController], samples: Sequence[SampleBatch],
                        step_costs: Sequence[np.ndarray], residuals: Sequence[np.ndarray],
                        config: PathIntegralConfig, kl_bounds: Sequence[float] | None = None
                        ) -> tuple[list[LinearGaussianController], list[PathIntegralResult]]:
    """The PI² correction of each LQR controller on its samples' residual costs (K kept).

    The temperature is the larger of the full cost's and the residual's dual solutions: the residual
    weights are then within the bound of uniform whatever their spread. The bound is
    ``config.kl_bound`` nats per step, or each condition's entry of ``kl_bounds`` (M,).
    """
    if kl_bounds is None:
        kl_bounds = [config.kl_bound] * len(lqr)
    controllers, results = [], []
    for controller, batch, costs, residual, bound in zip(lqr, samples, step_costs, residuals, kl_bounds):
        residual_to_go = costs_to_go(residual)  # M small updates
        temperature = np.maximum(temperatures(costs_to_go(costs), bound), temperatures(residual_to_go, bound))
        result = pi2_update(open_loop_samples(controller.k, controller.chol, batch.noise), residual_to_go,
                            controller.k, controller.cov, config, temperature=temperature)
        controllers.append(LinearGaussianController.from_covariance(controller.K, result.k, result.cov))
        results.append(result)
    return controllers, results


def step_kl(dynamics: Sequence[LinearGaussianDynamics], new: Sequence[LinearGaussianController],
            reference: Sequence[LinearGaussianController]) -> np.ndarray:
    """(M,) Σ_t KL(new ‖ reference) under the new controllers' marginals on the models."""
    new_batch = ControllerBatch.stack(new)
    marginals = forward_pass(DynamicsBatch.stack(dynamics), new_batch)
    return trajectory_kl(marginals, new_batch, ControllerBatch.stack(reference))


class PILQR(LocalControllerAlgorithm):
    """LQR on the fitted model plus PI² on its residual, under one KL bound per step."""

    name = "pilqr"
    config_class = PILQRConfig
    phases = "dynamics, C-step, PI² correction"

    def iterate(self, state: ControllersState, samples: list[SampleBatch], iteration: int,
                seed: int) -> tuple[ControllersState, IterationReport]:
        """Fit the models, judge the last step, split this one by the residual, take the LQR step, correct
        it with PI²."""
        seconds: dict[str, float] = {}
        local, config = state.local, self.config
        models = self.local.fit(local, samples, seed, iteration, seconds, sampled=local.controllers)
        dynamics, costs = models.fit.dynamics, models.costs
        started = time.perf_counter()
        residuals, shares = sample_residuals(models, local.controllers, samples)
        step_mult = local.step_mult
        rejected = np.zeros(len(samples), dtype=bool)
        if local.last is not None:  # the first C-step has nothing to adapt from
            step_mult = residual_step_mult(step_mult, shares, config.step, config.local.step_size)
            reference = state.reference_samples
            if config.reject_worse_steps and reference is not None:
                rejected = reference.rejected(models.sample_cost, models.sample_cost_se, config.local.step_size)
                step_mult = np.where(rejected, rejected_step_mult(local.step_mult, config.local.step_size), step_mult)
        targets = self.local.kl_targets(step_mult)
        result = config.local.lqr.solve(dynamics, costs, local.controllers, targets, local.eta)
        controllers, pi2_results = residual_correction(result.controllers, samples, models.step_costs, residuals,
                                                       config.pi2)
        eta = np.asarray(result.eta, dtype=np.float64)
        if rejected.any():  # back to the controller the rejected step started from, sampled again
            controllers = [local.last.reference[m] if rejected[m] else c for m, c in enumerate(controllers)]
            eta = np.where(rejected, local.eta, eta)
        kl_total = step_kl(dynamics, controllers, local.controllers)
        seconds["cstep"] = time.perf_counter() - started

        # What the next iteration judges its samples against: this iteration's samples (of the
        # controllers this step started from), or, where this step was rejected, the stored figures of
        # the controller gone back to, whose next samples are then not judged (they are of it again).
        reference_samples = ReferenceSamples(cost=models.sample_cost, cost_se=models.sample_cost_se,
                                             restarted=rejected)
        if rejected.any():
            reference_samples = kept_reference_samples(reference_samples, state.reference_samples, rejected)
        new_state = ControllersState(local=LocalControllerState(
            controllers=tuple(controllers), eta=eta, step_mult=step_mult, priors=models.fit.priors,
            last=LastCStep(reference=local.controllers, dynamics=dynamics, costs=costs)),
            reference_samples=reference_samples)
        metrics = {**cstep_metrics(models.fit, result.kl, targets, eta, step_mult, result.backward_passes,
                                   result.kept_reference),
                   "kl_total": kl_total.tolist(), "step_rejected": rejected.tolist(), "residual_share": shares.tolist(),
                   **pi2_metrics(pi2_results)}
        return new_state, IterationReport(sample_cost=models.sample_cost, metrics=metrics, seconds=seconds)
