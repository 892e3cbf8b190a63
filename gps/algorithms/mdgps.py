"""MDGPS (Montgomery & Levine, 2016): mirror-descent guided policy search.

Each iteration: fit dynamics; linearise the global policy around the samples; C-step — improve each
local controller by KL-constrained LQR with the linearised policy as the reference distribution (the
same backward pass as TrajOpt); S-step — fit the global policy to the new controllers by
precision-weighted regression. One step multiplier, shared by all conditions, is adapted from the
predicted versus actual improvement of the linearised policy.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gps.algorithms.base import IterationReport
from gps.algorithms.checkpoint import (controllers_from_arrays, controllers_to_arrays, dynamics_from_arrays,
                                       dynamics_to_arrays, priors_from_arrays, priors_to_arrays,
                                       quadratic_costs_from_arrays, quadratic_costs_to_arrays, read_state,
                                       require, write_state)
from gps.algorithms.global_policy import (GlobalPolicyConfig, ObservingPolicy, build_global_policy,
                                          controller_targets, observed_indices, policy_inputs)
from gps.algorithms.initial import InitialControllerConfig, initial_controllers
from gps.algorithms.traj_opt import DynamicsFitter, fit_local_models, laplace_costs
from gps.controllers.linear_gaussian import LinearGaussianController
from gps.costs.base import QuadraticCost
from gps.dynamics.linear_gaussian import LinearGaussianDynamics
from gps.dynamics.mixture_prior import NormalisedMixture
from gps.dynamics.prior import DynamicsPrior, DynamicsPriorConfig
from gps.errors import UserError
from gps.policy_opt.linearization import PolicyLinearizationConfig, fit_policy_prior, linearize_policy
from gps.policy_opt.policy import GlobalPolicy
from gps.policy_opt.trainer import PolicyTrainer
from gps.samples import SampleBatch
from gps.task import Task
from gps.traj_opt.batch import ControllerBatch, DynamicsBatch
from gps.traj_opt.dual import KLConstrainedLQR
from gps.traj_opt.forward import forward_pass
from gps.traj_opt.kl import trajectory_kl
from gps.traj_opt.step_size import StepSizeConfig, adapt_step_mult, kl_target

POLICY_FILE = "policy.safetensors"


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
            covariance as exploration) instead of the local controllers.
        initial_eta: η warm start at the first C-step.
        initial_step_mult: the shared step multiplier at the first C-step.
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

    def __post_init__(self) -> None:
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
        step_mult: (M,) the shared step multiplier (equal entries).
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


def _seed(seed: int, iteration: int, stream: int) -> int:
    return int(np.random.SeedSequence([seed, iteration, stream]).generate_state(1)[0])


class MDGPS:
    """Mirror-descent GPS with the shared iteration interface of ``TrajOpt``."""

    name = "mdgps"

    def __init__(self, config: MDGPSConfig, task: Task) -> None:
        self.config = config
        self.task = task
        self.n_conditions = task.agent.n_conditions
        self.fitter = DynamicsFitter(config.dynamics, per_condition=True)
        try:
            self.observed = observed_indices(task.agent.layout, config.policy.observed_state)
        except ValueError as error:
            raise UserError(f"algorithm.policy.{error}") from None

    # -- the iteration ----------------------------------------------------------------------------------

    def initial_state(self) -> MDGPSState:
        M = self.n_conditions
        try:
            policy = build_global_policy(self.config.policy, self.task)
        except ValueError as error:
            raise UserError(str(error)) from None
        return MDGPSState(controllers=initial_controllers(self.config.initial_controller, self.task),
                          eta=np.full(M, self.config.initial_eta), step_mult=np.full(M, self.config.initial_step_mult),
                          priors=self.fitter.empty_priors(M), policy=policy)

    def global_policy(self, state: MDGPSState) -> ObservingPolicy | None:
        """The trained global policy as the agent rolls it out; None before the first S-step."""
        return ObservingPolicy(state.policy, self.observed) if state.policy.normalization_fitted else None

    def sampling_policies(self, state: MDGPSState):
        policy = self.global_policy(state)
        if self.config.sample_on_policy and policy is not None:
            return [policy] * self.n_conditions
        return list(state.controllers)

    def iterate(self, state: MDGPSState, samples: list[SampleBatch], iteration: int,
                seed: int) -> tuple[MDGPSState, IterationReport]:
        seconds: dict[str, float] = {}
        priors, dynamics, costs, sample_cost = fit_local_models(self.fitter, self.task, state.priors, samples,
                                                                seed, iteration, seconds)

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
                                                      _seed(seed, iteration, 2))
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
        _, after = self.linearize(policy, inputs, samples, policy_prior, seed=None)
        kl_policy = trajectory_kl(result.marginals, ControllerBatch.stack(controllers), ControllerBatch.stack(after))

        new_state = MDGPSState(controllers=controllers, eta=result.eta, step_mult=step_mult, priors=priors,
                               policy=policy, policy_prior=policy_prior,
                               last=LastMDGPSIteration(linearizations=linearizations, dynamics=dynamics,
                                                       costs=tuple(costs)))
        metrics = {"kl": result.kl.tolist(), "kl_target": targets.tolist(), "eta": result.eta.tolist(),
                   "step_mult": np.asarray(step_mult).tolist(),
                   "cstep_backward_passes": np.asarray(result.backward_passes).tolist(),
                   "policy_loss": float(sstep.final_loss), "kl_policy": kl_policy.tolist()}
        return new_state, IterationReport(sample_cost=sample_cost, metrics=metrics, seconds=seconds)

    def sstep(self, trainer: PolicyTrainer, policy: GlobalPolicy, inputs, samples, controllers, iteration: int,
              stream: int):
        """Fit π_θ to the controllers' actions at the sampled states, weighted by their precisions."""
        mean, precision = controller_targets(samples, controllers)
        return trainer.train(policy, inputs, mean, precision, iteration=2 * iteration + stream)

    def linearize(self, policy: GlobalPolicy, inputs, samples: list[SampleBatch],
                  previous: NormalisedMixture | None, seed: int | None):
        """Refit the policy prior (unless ``seed`` is None: reuse ``previous``) and linearise per condition."""
        config = self.config.policy_linearization
        flat_mean = policy.mean_actions(inputs)
        means, start = [], 0
        for batch in samples:
            means.append(flat_mean[start:start + batch.N * batch.T].reshape(batch.N, batch.T, -1))
            start += batch.N * batch.T
        X = [batch.X for batch in samples]
        prior = previous if seed is None else fit_policy_prior(X, means, seed, previous, config)
        linearizations = tuple(linearize_policy(x, mu, policy.covariance, prior, config) for x, mu in zip(X, means))
        return prior, linearizations

    def adapted_step_mult(self, state: MDGPSState, linearizations, dynamics, costs) -> np.ndarray:
        """One multiplier for all conditions, from improvements averaged over conditions.

        previous: the last linearised policy under the last dynamics; predicted: the controllers
        of the last C-step under the last dynamics; actual: the current linearised policy under the
        current dynamics (all Laplace estimates of the expected cost).
        """
        last = state.last
        previous = laplace_costs(last.dynamics, last.linearizations, last.costs).mean()
        predicted = laplace_costs(last.dynamics, state.controllers, last.costs).mean()
        actual = laplace_costs(dynamics, linearizations, costs).mean()
        shared = adapt_step_mult(state.step_mult[:1], np.array([previous]), np.array([predicted]),
                                 np.array([actual]), self.config.step_size)
        return np.full(self.n_conditions, shared[0])

    # -- checkpoints -------------------------------------------------------------------------------------

    def save_checkpoint(self, state: MDGPSState, folder: Path) -> None:
        arrays: dict[str, np.ndarray] = {"eta": state.eta, "step_mult": np.asarray(state.step_mult)}
        arrays.update(controllers_to_arrays(state.controllers, "controller"))
        arrays.update(priors_to_arrays(state.priors, "prior"))
        if state.policy_prior is not None:
            arrays.update(state.policy_prior.to_arrays("policy_prior/"))
        if state.last is not None:
            arrays.update(controllers_to_arrays(state.last.linearizations, "last/linearization"))
            arrays.update(dynamics_to_arrays(state.last.dynamics, "last/dynamics"))
            arrays.update(quadratic_costs_to_arrays(state.last.costs, "last/cost"))
        meta = {"algorithm": self.name, "n_conditions": self.n_conditions, "has_last": state.last is not None,
                "has_policy_prior": state.policy_prior is not None}
        write_state(folder, arrays, meta)
        state.policy.save(folder / POLICY_FILE)

    def load_checkpoint(self, folder: Path) -> MDGPSState:
        arrays, meta = read_state(folder)
        if meta.get("algorithm") != self.name:
            raise UserError(f"checkpoint is from algorithm {meta.get('algorithm')!r}, not {self.name!r}")
        M = self.n_conditions
        if meta.get("n_conditions") != M:
            raise UserError(f"checkpoint has {meta.get('n_conditions')} conditions, the task has {M}")
        agent = self.task.agent
        shape = (agent.T, agent.dU, agent.layout.dim)
        policy = load_policy_into(build_global_policy(self.config.policy, self.task), folder / POLICY_FILE)
        policy_prior = None
        if meta.get("has_policy_prior"):
            try:
                policy_prior = NormalisedMixture.from_arrays(arrays, "policy_prior/")
            except (KeyError, ValueError) as error:
                raise UserError(f"checkpoint policy prior is malformed ({error})") from None
        last = None
        if meta.get("has_last"):
            last = LastMDGPSIteration(linearizations=controllers_from_arrays(arrays, "last/linearization", M, shape),
                                      dynamics=dynamics_from_arrays(arrays, "last/dynamics", M),
                                      costs=quadratic_costs_from_arrays(arrays, "last/cost", M))
        return MDGPSState(controllers=controllers_from_arrays(arrays, "controller", M, shape),
                          eta=require(arrays, "eta", (M,)), step_mult=require(arrays, "step_mult", (M,)),
                          priors=priors_from_arrays(arrays, "prior", M, self.config.dynamics), policy=policy,
                          policy_prior=policy_prior, last=last)


def load_policy_into(policy: GlobalPolicy, path: Path) -> GlobalPolicy:
    """Load saved weights into a policy of the expected shape; a mismatch or corrupt file is a UserError."""
    if not path.is_file():
        raise UserError(f"policy file {path} is missing")
    try:
        policy.load_state(path)
    except (ValueError, OSError, RuntimeError) as error:
        raise UserError(f"policy file {path} does not fit this task's policy or is corrupt ({error})") from None
    return policy
