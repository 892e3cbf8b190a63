"""MDGPS (Montgomery & Levine, 2016): mirror-descent guided policy search.

Each iteration: fit dynamics; linearise the global policy around the samples; C-step — improve each
local controller by KL-constrained LQR with the linearised policy as the reference distribution (the
same backward pass as TrajOpt); S-step — fit the global policy to the new controllers by
precision-weighted regression. The step multiplier is adapted from the predicted versus actual
improvement of the linearised policy: per condition (as the reference code does), or one shared by all
conditions from their mean improvements.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gps.algorithms.base import IterationReport
from gps.algorithms.checkpoint import (controllers_from_arrays, controllers_to_arrays, dynamics_from_arrays,
                                       dynamics_to_arrays, quadratic_costs_from_arrays, quadratic_costs_to_arrays)
from gps.algorithms.global_policy import (POLICY_FILE, GlobalPolicyAlgorithm, GlobalPolicyConfig,
                                          controller_targets, linearize_global_policy, load_policy_into,
                                          policy_inputs, row_time_steps, stream_seed)
from gps.algorithms.initial import InitialControllerConfig, initial_controllers
from gps.algorithms.traj_opt import fit_local_models, laplace_costs, model_and_cstep_metrics
from gps.controllers.linear_gaussian import LinearGaussianController
from gps.costs.base import QuadraticCost
from gps.dynamics.linear_gaussian import LinearGaussianDynamics
from gps.dynamics.mixture_prior import NormalisedMixture
from gps.dynamics.prior import DynamicsPrior, DynamicsPriorConfig
from gps.policy_opt.linearization import PolicyLinearizationConfig
from gps.policy_opt.policy import GlobalPolicy
from gps.policy_opt.trainer import PolicyTrainer
from gps.samples import SampleBatch
from gps.traj_opt.batch import ControllerBatch
from gps.traj_opt.dual import KLConstrainedLQR
from gps.traj_opt.kl import trajectory_kl
from gps.traj_opt.step_size import StepSizeConfig, adapt_step_mult, kl_target

__all__ = ["MDGPS", "MDGPSConfig", "MDGPSState", "POLICY_FILE", "STEP_RULES", "load_policy_into"]

STEP_RULES = ("per_condition", "shared")



@dataclass(frozen=True)
class MDGPSConfig:
    """Settings of MDGPS.

    Args:
        dynamics: the GMM dynamics prior (one per condition).
        lqr: the KL-constrained LQR and its dual search on η.
        step_size: KL step per time step and its adaptation bounds.
        initial_controller: the first local controllers.
        policy: the global policy network and its S-step.
        policy_linearization: the GMM prior and regression that linearise the policy.
        sample_on_policy: after the first iteration, sample from the global policy (with its
            per-step covariance Σ_π,t as exploration) instead of the local controllers.
        initial_eta: η warm start at the first C-step.
        initial_step_mult: the step multiplier at the first C-step.
        step_rule: ``"shared"``: one multiplier from the predicted and actual improvements averaged
            over conditions; ``"per_condition"`` (the reference code's rule): each condition's from its
            own. The per-condition estimates rest on each condition's own few samples and policy
            linearisation, and on arm_reach_mdgps they swing by 10x between iterations and collapse
            to the floor late in a run (``benchmarks/bench_seeds.py --set algorithm.step_rule=...``).
    """

    dynamics: DynamicsPriorConfig = field(default_factory=DynamicsPriorConfig)
    lqr: KLConstrainedLQR = field(default_factory=KLConstrainedLQR)
    step_size: StepSizeConfig = field(default_factory=StepSizeConfig)
    initial_controller: InitialControllerConfig = field(default_factory=InitialControllerConfig)
    policy: GlobalPolicyConfig = field(default_factory=GlobalPolicyConfig)
    policy_linearization: PolicyLinearizationConfig = field(default_factory=PolicyLinearizationConfig)
    sample_on_policy: bool = False
    initial_eta: float = 1.0
    initial_step_mult: float = 1.0
    step_rule: str = "shared"

    def __post_init__(self) -> None:
        if self.step_rule not in STEP_RULES:
            raise ValueError(f"step_rule must be one of {', '.join(STEP_RULES)}, got {self.step_rule!r}")
        if not self.initial_eta > 0:
            raise ValueError(f"initial_eta must be positive, got {self.initial_eta}")
        if not self.initial_step_mult > 0:
            raise ValueError(f"initial_step_mult must be positive, got {self.initial_step_mult}")


@dataclass(frozen=True)
class LastMDGPSIteration:
    """What the step adjustment needs from the previous iteration, per condition."""

    linearizations: tuple[LinearGaussianController, ...]  # π̄ the previous C-step was constrained to
    dynamics: tuple[LinearGaussianDynamics, ...]
    costs: tuple[QuadraticCost, ...]


@dataclass(frozen=True)
class MDGPSState:
    """The algorithm's state between iterations.

    Args:
        controllers: the local controllers from the last C-step (sampled unless on-policy).
        eta: (M,) last C-step multipliers.
        step_mult: (M,) step multipliers (equal entries under the shared step rule).
        priors: dynamics priors, one per condition.
        policy: the global policy (its weights are updated in place by each S-step).
        policy_prior: the mixture over [x; μ_θ] from the last linearisation; None before it.
        last: the previous iteration's linearisations, dynamics and costs; None before iteration 1.
    """

    controllers: tuple[LinearGaussianController, ...]
    eta: np.ndarray
    step_mult: np.ndarray
    priors: tuple[DynamicsPrior, ...]
    policy: GlobalPolicy
    policy_prior: NormalisedMixture | None = None
    last: LastMDGPSIteration | None = None


class MDGPS(GlobalPolicyAlgorithm):
    """Mirror-descent GPS with the shared iteration interface of ``TrajOpt``."""

    name = "mdgps"

    # -- the iteration ----------------------------------------------------------------------------------

    def initial_state(self) -> MDGPSState:
        M = self.n_conditions
        return MDGPSState(controllers=initial_controllers(self.config.initial_controller, self.task),
                          eta=np.full(M, self.config.initial_eta), step_mult=np.full(M, self.config.initial_step_mult),
                          priors=self.fitter.empty_priors(M), policy=self.new_policy())

    def iterate(self, state: MDGPSState, samples: list[SampleBatch], iteration: int,
                seed: int) -> tuple[MDGPSState, IterationReport]:
        seconds: dict[str, float] = {}
        local = fit_local_models(self.fitter, self.task, state.priors, samples, seed, iteration, seconds,
                                 controllers=self.sampled_controllers(state))
        priors, dynamics, costs, sample_cost = local.fit.priors, local.fit.dynamics, local.costs, local.sample_cost

        policy, trainer = state.policy, PolicyTrainer(self.config.policy.sstep)
        inputs = policy_inputs(samples, self.observed, policy.uses_images)
        sstep_seconds = 0.0
        if not policy.normalization_fitted:
            # The first iteration catches the untrained policy up with the initial controllers.
            clock = time.perf_counter()
            self.sstep(trainer, policy, inputs, samples, state.controllers, iteration, stream=0)
            sstep_seconds += time.perf_counter() - clock

        clock = time.perf_counter()
        policy_prior, linearizations = self.linearize(policy, inputs, samples, state.policy_prior,
                                                      stream_seed(seed, iteration, 2))
        seconds["policy_fit"] = time.perf_counter() - clock

        clock = time.perf_counter()
        step_mult = state.step_mult
        if state.last is not None:
            step_mult = self.adapted_step_mult(state, linearizations, dynamics, costs)
        targets = kl_target(step_mult, self.task.agent.T, self.config.step_size)
        result = self.config.lqr.solve(dynamics, costs, linearizations, targets, state.eta)
        controllers = tuple(result.controllers)
        seconds["cstep"] = time.perf_counter() - clock

        clock = time.perf_counter()
        sstep = self.sstep(trainer, policy, inputs, samples, controllers, iteration, stream=1)
        sstep_seconds += time.perf_counter() - clock
        seconds["sstep"] = sstep_seconds

        # How far the trained policy is from the new controllers, under their own marginals.
        clock = time.perf_counter()
        _, after = self.linearize(policy, inputs, samples, policy_prior, seed=None)
        kl_policy = trajectory_kl(result.marginals, ControllerBatch.stack(controllers), ControllerBatch.stack(after))
        seconds["policy_fit"] += time.perf_counter() - clock

        new_state = MDGPSState(controllers=controllers, eta=result.eta, step_mult=step_mult, priors=priors,
                               policy=policy, policy_prior=policy_prior,
                               last=LastMDGPSIteration(linearizations=linearizations, dynamics=dynamics,
                                                       costs=tuple(costs)))
        metrics = {"kl": result.kl.tolist(), "kl_target": targets.tolist(), "eta": result.eta.tolist(),
                   "step_mult": np.asarray(step_mult).tolist(),
                   "cstep_backward_passes": np.asarray(result.backward_passes).tolist(),
                   "policy_loss": float(sstep.final_loss), "kl_policy": kl_policy.tolist(),
                   **model_and_cstep_metrics(local.fit, result.kept_reference)}
        return new_state, IterationReport(sample_cost=sample_cost, metrics=metrics, seconds=seconds)

    def sstep(self, trainer: PolicyTrainer, policy: GlobalPolicy, inputs, samples, controllers, iteration: int,
              stream: int):
        """Fit π_θ to the controllers' actions at the sampled states, weighted by their precisions."""
        mean, precision = controller_targets(samples, controllers)
        return trainer.train(policy, inputs, mean, precision, row_time_steps(samples),
                             iteration=2 * iteration + stream)

    def linearize(self, policy: GlobalPolicy, inputs, samples: list[SampleBatch],
                  previous: NormalisedMixture | None, seed: int | None):
        """Refit the policy prior (unless ``seed`` is None: reuse ``previous``) and linearise per condition."""
        return linearize_global_policy(policy, inputs, samples, previous, seed, self.config.policy_linearization)

    def adapted_step_mult(self, state: MDGPSState, linearizations, dynamics, costs) -> np.ndarray:
        """(M,) multipliers from predicted versus actual improvement, per the config's step rule.

        previous: the last linearised policy under the last dynamics; predicted: the controllers
        of the last C-step under the last dynamics; actual: the current linearised policy under the
        current dynamics (all Laplace estimates of the expected cost, (M,) each).
        """
        last = state.last
        previous = laplace_costs(last.dynamics, last.linearizations, last.costs)
        predicted = laplace_costs(last.dynamics, state.controllers, last.costs)
        actual = laplace_costs(dynamics, linearizations, costs)
        if self.config.step_rule == "per_condition":
            return adapt_step_mult(state.step_mult, previous, predicted, actual, self.config.step_size)
        shared = adapt_step_mult(state.step_mult[:1], previous.mean(keepdims=True), predicted.mean(keepdims=True),
                                 actual.mean(keepdims=True), self.config.step_size)
        return np.full(self.n_conditions, shared[0])

    # -- checkpoints -------------------------------------------------------------------------------------

    def save_checkpoint(self, state: MDGPSState, folder: Path) -> None:
        arrays: dict[str, np.ndarray] = {}
        if state.last is not None:
            arrays.update(controllers_to_arrays(state.last.linearizations, "last/linearization"))
            arrays.update(dynamics_to_arrays(state.last.dynamics, "last/dynamics"))
            arrays.update(quadratic_costs_to_arrays(state.last.costs, "last/cost"))
        self.save_common(state, folder, arrays, {"has_last": state.last is not None})

    def load_checkpoint(self, folder: Path) -> MDGPSState:
        arrays, meta, fields = self.load_common(folder)
        M = self.n_conditions
        last = None
        if meta.get("has_last"):
            last = LastMDGPSIteration(
                linearizations=controllers_from_arrays(arrays, "last/linearization", M, self.controller_shape),
                dynamics=dynamics_from_arrays(arrays, "last/dynamics", M),
                costs=quadratic_costs_from_arrays(arrays, "last/cost", M))
        return MDGPSState(**fields, last=last)
