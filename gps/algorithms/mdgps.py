"""MDGPS (Montgomery & Levine, 2016): mirror-descent guided policy search.

Each iteration: linearise the global policy around the samples; fit dynamics (each model checked under
the controller that drew its samples and, with ``local.dynamics.check_under_reference``, under the
linearised policy too); C-step — improve
each local controller by KL-constrained LQR with the linearised policy as the reference distribution
(the same backward pass as TrajOpt); S-step — fit the global policy to the new controllers by
precision-weighted regression. The step multiplier is adapted from the predicted versus actual
improvement of the linearised policy: per condition (as the reference code does), or one shared by all
conditions from their mean improvements.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from gps.algorithms.base import IterationReport
from gps.algorithms.global_policy import (POLICY_FILE, GlobalPolicyAlgorithm, GlobalPolicyConfig, load_policy_into,
                                          stream_seed)
from gps.algorithms.local_controllers import (LastCStep, LocalControllerConfig, LocalControllerState, LocalModels,
                                              cost_estimates, cstep_metrics)
from gps.checks import one_of
from gps.config import Config
from gps.controllers.linear_gaussian import LinearGaussianController
from gps.dynamics.mixture_prior import NormalisedMixture
from gps.policy_opt.linearization import PolicyLinearizationConfig
from gps.policy_opt.policy import GlobalPolicy
from gps.policy_opt.trainer import PolicyTrainer
from gps.samples import SampleBatch
from gps.timing import timed
from gps.traj_opt.batch import ControllerBatch
from gps.traj_opt.dual import TrajOptResult
from gps.traj_opt.kl import trajectory_kl
from gps.traj_opt.step_size import adapt_step_mult

__all__ = ["MDGPS", "MDGPSConfig", "MDGPSState", "POLICY_FILE", "STEP_RULES", "load_policy_into"]

STEP_RULES = ("per_condition", "shared")


@dataclass(frozen=True)
class MDGPSConfig(Config):
    """Settings of MDGPS.

    Args:
        local: the local controllers: dynamics prior, LQR, step size, initial controllers, η and step
            multiplier at the first C-step.
        policy: the global policy network and its S-step.
        policy_linearization: the GMM prior and regression that linearise the policy.
        sample_on_policy: after the first iteration, sample from the global policy (with its
            per-step covariance Σ_π,t as exploration) instead of the local controllers.
        step_rule: ``"shared"``: one multiplier from the predicted and actual improvements averaged
            over conditions; ``"per_condition"`` (the reference code's rule): each condition's from its
            own. The per-condition estimates rest on each condition's own few samples and policy
            linearisation, and on arm_reach_mdgps they swing by 10x between iterations and collapse
            to the floor late in a run (``benchmarks/bench_seeds.py --set algorithm.step_rule=...``).
    """

    local: LocalControllerConfig = field(default_factory=LocalControllerConfig)
    policy: GlobalPolicyConfig = field(default_factory=GlobalPolicyConfig)
    policy_linearization: PolicyLinearizationConfig = field(default_factory=PolicyLinearizationConfig)
    sample_on_policy: bool = False
    step_rule: str = "shared"

    def __post_init__(self) -> None:
        super().__post_init__()
        one_of("MDGPSConfig.step_rule", self.step_rule, STEP_RULES)


@dataclass(frozen=True)
class MDGPSState:
    """The algorithm's state between iterations.

    Args:
        local: the local controllers (sampled unless on-policy); ``local.last.reference`` holds the
            linearised policies π̄ the last C-step was constrained to; ``local.step_mult`` has equal
            entries under the shared step rule.
        policy: the global policy (its weights are updated in place by each S-step).
        policy_prior: the mixture over [x; μ_θ] from the last linearisation; None before it.
    """

    local: LocalControllerState
    policy: GlobalPolicy
    policy_prior: NormalisedMixture | None = None


class MDGPS(GlobalPolicyAlgorithm):
    """Mirror-descent GPS with the shared iteration interface of ``TrajOpt``."""

    name = "mdgps"
    config_class = MDGPSConfig
    announces_sampling = True  # iterate's ``ready``: the C-step's controllers, before the S-step (off-policy)

    # -- the iteration ----------------------------------------------------------------------------------

    def initial_state(self) -> MDGPSState:
        return MDGPSState(local=self.local.initial_state(), policy=self.new_policy())

    def iterate(self, state: MDGPSState, samples: list[SampleBatch], iteration: int,
                seed: int, ready: Callable[[list], None] | None = None) -> tuple[MDGPSState, IterationReport]:
        seconds: dict[str, float] = {}
        local = state.local
        policy, trainer = state.policy, PolicyTrainer(self.config.policy.sstep)
        inputs = self.policy_rows(policy, samples)
        if not policy.normalization_fitted:
            # The first iteration catches the untrained policy up with the initial controllers.
            with timed(seconds, "sstep"):
                self.sstep(trainer, policy, inputs, samples, local.controllers, iteration, stream=0, seed=seed)

        with timed(seconds, "policy_fit"):
            policy_prior, linearizations = self.linearize(policy, inputs, samples, state.policy_prior,
                                                          stream_seed(seed, iteration, 2))

        # The C-step's reference, for the model check under it (``local.dynamics.check_under_reference``).
        models = self.local.fit(local, samples, seed, iteration, seconds, sampled=self.sampled_controllers(state),
                                references=linearizations)
        dynamics, costs, sample_cost = models.fit.dynamics, models.costs, models.sample_cost

        with timed(seconds, "cstep"):
            step_mult, result, controllers, own_metrics = self.cstep(local, models, linearizations, samples)
            targets = self.local.kl_targets(step_mult)
        if ready is not None and not self.config.sample_on_policy:
            ready(list(controllers))  # the next iteration's sampling policies, final before the S-step

        with timed(seconds, "sstep"):
            sstep = self.sstep(trainer, policy, inputs, samples, controllers, iteration, stream=1, seed=seed)

        # How far the trained policy is from the new controllers, under their own marginals.
        with timed(seconds, "policy_fit"):
            _, after = self.linearize(policy, inputs, samples, policy_prior, seed=None, policy_mean=sstep.mean_actions)
            kl_policy = trajectory_kl(result.marginals, ControllerBatch.stack(controllers),
                                      ControllerBatch.stack(after))

        new_state = MDGPSState(
            local=LocalControllerState(controllers=controllers, eta=result.eta, step_mult=step_mult,
                                       priors=models.fit.priors,
                                       last=LastCStep(reference=linearizations, dynamics=dynamics, costs=costs)),
            policy=policy, policy_prior=policy_prior)
        metrics = {**cstep_metrics(models.fit, result.kl, targets, result.eta, step_mult, result.backward_passes,
                                   result.kept_reference),
                   "policy_loss": float(sstep.final_loss), "kl_policy": kl_policy.tolist(), **own_metrics}
        if sstep.prediction_error is not None:  # RMS of the image policy's state estimate, normalised units
            metrics["policy_prediction_rms"] = sstep.prediction_error
        if self.config.policy.sstep.convergence is not None:  # the gradient steps the stopping rule let it take
            metrics["policy_sstep_steps"] = int(sstep.loss_history.shape[0])
        return new_state, IterationReport(sample_cost=sample_cost, metrics=metrics, seconds=seconds)

    def cstep(self, local: LocalControllerState, models: LocalModels, linearizations, samples: list[SampleBatch]
              ) -> tuple[np.ndarray, TrajOptResult, tuple[LinearGaussianController, ...], dict]:
        """The step multipliers, then KL-constrained LQR with the linearised policies as reference.

        Returns:
            (M,) step multipliers; the LQR's result (its ``marginals`` those of the new controllers);
            the new controllers; further metrics (none here).
        """
        step_mult = local.step_mult
        if local.last is not None:
            step_mult = self.adapted_step_mult(local, linearizations, models.fit.dynamics, models.costs)
        targets = self.local.kl_targets(step_mult)
        result = self.config.local.lqr.solve(models.fit.dynamics, models.costs, linearizations, targets, local.eta)
        return step_mult, result, tuple(result.controllers), {}

    def adapted_step_mult(self, local: LocalControllerState, linearizations, dynamics, costs) -> np.ndarray:
        """(M,) multipliers from predicted versus actual improvement, per the config's step rule.

        previous: the last linearised policy under the last dynamics; predicted: the controllers
        of the last C-step under the last dynamics; actual: the current linearised policy under the
        current dynamics (:func:`gps.algorithms.local_controllers.cost_estimates`).
        """
        if self.config.step_rule == "per_condition":
            return self.local.adapted_step_mult(local, dynamics, costs, achieved=linearizations)
        return self.shared_step_mult(local, linearizations, dynamics, costs)

    def shared_step_mult(self, local: LocalControllerState, linearizations, dynamics, costs) -> np.ndarray:
        """(M,) equal multipliers, adapted from the improvements' means over the conditions."""
        estimates = cost_estimates(local.last, local.controllers, dynamics, costs, achieved=linearizations)
        shared = adapt_step_mult(local.step_mult[:1], estimates.previous.mean(keepdims=True),
                                 estimates.predicted.mean(keepdims=True), estimates.actual.mean(keepdims=True),
                                 self.config.local.step_size)
        return np.full(self.n_conditions, shared[0])

    # -- checkpoints -------------------------------------------------------------------------------------

    def save_checkpoint(self, state: MDGPSState, folder: Path) -> None:
        self.save_common(state, folder, {}, {})

    def load_checkpoint(self, folder: Path) -> MDGPSState:
        _, _, fields = self.load_common(folder)
        return MDGPSState(**fields)
