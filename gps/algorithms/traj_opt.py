"""TrajOpt: local linear-Gaussian controllers improved by KL-constrained LQR (KL to the previous controller)."""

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
from gps.algorithms.initial import InitialControllerConfig, initial_controllers
from gps.controllers.linear_gaussian import LinearGaussianController
from gps.costs.base import QuadraticCost
from gps.dynamics.fit import fit_dynamics
from gps.dynamics.linear_gaussian import LinearGaussianDynamics
from gps.dynamics.prior import DynamicsPrior, DynamicsPriorConfig
from gps.errors import UserError
from gps.samples import SampleBatch
from gps.task import Task
from gps.traj_opt.batch import ControllerBatch, CostBatch, DynamicsBatch
from gps.traj_opt.dual import KLConstrainedLQR
from gps.traj_opt.forward import expected_cost, forward_pass
from gps.traj_opt.step_size import StepSizeConfig, adapt_step_mult, kl_target


@dataclass(frozen=True)
class TrajOptConfig:
    """Settings of trajectory-centric GPS (no global policy).

    Args:
        dynamics: the GMM dynamics prior and regression settings.
        lqr: the KL-constrained LQR and its dual search on η.
        step_size: KL step (per time step) and its adaptation bounds.
        initial_controller: how the first controllers are built.
        initial_eta: η warm start at the first C-step.
        initial_step_mult: step multiplier at the first C-step.
        prior_per_condition: one dynamics prior per condition (True) or one shared by all.
    """

    dynamics: DynamicsPriorConfig = field(default_factory=DynamicsPriorConfig)
    lqr: KLConstrainedLQR = field(default_factory=KLConstrainedLQR)
    step_size: StepSizeConfig = field(default_factory=StepSizeConfig)
    initial_controller: InitialControllerConfig = field(default_factory=InitialControllerConfig)
    initial_eta: float = 1.0
    initial_step_mult: float = 1.0
    prior_per_condition: bool = True

    def __post_init__(self) -> None:
        if not self.initial_eta > 0:
            raise ValueError(f"initial_eta must be positive, got {self.initial_eta}")
        if not self.initial_step_mult > 0:
            raise ValueError(f"initial_step_mult must be positive, got {self.initial_step_mult}")


@dataclass(frozen=True)
class LastIteration:
    """What step-size adaptation needs from the previous iteration, per condition."""

    controllers: tuple[LinearGaussianController, ...]  # the controllers that were sampled
    dynamics: tuple[LinearGaussianDynamics, ...]
    costs: tuple[QuadraticCost, ...]


@dataclass(frozen=True)
class TrajOptState:
    """The algorithm's whole state between iterations (a value, replaced each iteration).

    Args:
        controllers: the controllers to sample at the next iteration, one per condition.
        eta: (M,) the last C-step's multipliers (warm start of the next dual search).
        step_mult: (M,) step multipliers.
        priors: one dynamics prior per condition (or a single shared one).
        last: the previous iteration's controllers, dynamics and costs; None before iteration 1.
    """

    controllers: tuple[LinearGaussianController, ...]
    eta: np.ndarray
    step_mult: np.ndarray
    priors: tuple[DynamicsPrior, ...]
    last: LastIteration | None = None


def laplace_costs(dynamics, controllers, costs) -> np.ndarray:
    """Expected total cost (M,) of each controller under linear-Gaussian dynamics and a quadratic cost."""
    marginals = forward_pass(DynamicsBatch.stack(dynamics), ControllerBatch.stack(controllers))
    return expected_cost(marginals, CostBatch.stack(costs))


def controller_step_mult(last: "LastIteration", controllers, dynamics, costs, step_mult: np.ndarray,
                         config: StepSizeConfig) -> np.ndarray:
    """Per condition (M,): the next step multiplier from the last C-step's improvement.

    previous: the controllers sampled at the last iteration under its dynamics and cost; predicted:
    ``controllers`` (that C-step's output, sampled now) under the same; actual: ``controllers``
    under this iteration's dynamics and cost (all Laplace estimates of the expected cost).
    """
    previous = laplace_costs(last.dynamics, last.controllers, last.costs)
    predicted = laplace_costs(last.dynamics, controllers, last.costs)
    actual = laplace_costs(dynamics, controllers, costs)
    return adapt_step_mult(step_mult, previous, predicted, actual, config)


def sample_costs(task: Task, samples: list[SampleBatch]):
    """Per condition: the quadratic cost expansion and the mean total cost of the samples."""
    quadratic, totals = [], []
    for batch in samples:
        expansion = task.cost.evaluate(batch)
        quadratic.append(QuadraticCost.from_expansion(expansion, batch.X, batch.U))
        totals.append(float(expansion.l.sum(axis=1).mean()))
    return quadratic, np.array(totals)


class DynamicsFitter:
    """Updates the GMM priors with new samples and fits per-condition dynamics."""

    def __init__(self, config: DynamicsPriorConfig, per_condition: bool) -> None:
        self.config = config
        self.per_condition = per_condition

    def empty_priors(self, n_conditions: int) -> tuple[DynamicsPrior, ...]:
        return tuple(DynamicsPrior(self.config) for _ in range(n_conditions if self.per_condition else 1))

    def update(self, priors: tuple[DynamicsPrior, ...], samples: list[SampleBatch], seed: int, iteration: int):
        """New priors and dynamics (one per condition) from this iteration's samples."""
        if self.per_condition:
            priors = tuple(prior.update(batch.X, batch.U, seed=_mixture_seed(seed, iteration, m))
                           for m, (prior, batch) in enumerate(zip(priors, samples)))
            per_condition = priors
        else:
            X = np.concatenate([batch.X for batch in samples])
            U = np.concatenate([batch.U for batch in samples])
            priors = (priors[0].update(X, U, seed=_mixture_seed(seed, iteration, 0)),)
            per_condition = priors * len(samples)
        dynamics = tuple(fit_dynamics(batch.X, batch.U, prior, self.config.regularization)
                         for batch, prior in zip(samples, per_condition))
        return priors, dynamics


def fit_local_models(fitter: DynamicsFitter, task: Task, priors, samples: list[SampleBatch], seed: int,
                     iteration: int, seconds: dict[str, float]):
    """What every algorithm fits first: priors and dynamics, then the cost expansions.

    Returns:
        (priors, dynamics, quadratic costs, mean sample cost (M,)); records ``seconds["dynamics"]``
        and ``seconds["cost"]``.
    """
    started = time.perf_counter()
    priors, dynamics = fitter.update(priors, samples, seed, iteration)
    seconds["dynamics"] = time.perf_counter() - started
    started = time.perf_counter()
    costs, sample_cost = sample_costs(task, samples)
    seconds["cost"] = time.perf_counter() - started
    return priors, dynamics, costs, sample_cost


def _mixture_seed(seed: int, iteration: int, condition: int) -> int:
    return int(np.random.SeedSequence([seed, iteration, 1, condition]).generate_state(1)[0])


class TrajOpt:
    """Trajectory optimisation with KL(p_new ‖ p_previous) ≤ ε, ε adapted from the model's predictions."""

    name = "traj_opt"

    def __init__(self, config: TrajOptConfig, task: Task) -> None:
        self.config = config
        self.task = task
        self.n_conditions = task.agent.n_conditions
        self.fitter = DynamicsFitter(config.dynamics, config.prior_per_condition)

    def initial_state(self) -> TrajOptState:
        M = self.n_conditions
        return TrajOptState(controllers=initial_controllers(self.config.initial_controller, self.task),
                            eta=np.full(M, self.config.initial_eta),
                            step_mult=np.full(M, self.config.initial_step_mult),
                            priors=self.fitter.empty_priors(M))

    def sampling_policies(self, state: TrajOptState):
        return list(state.controllers)

    def iterate(self, state: TrajOptState, samples: list[SampleBatch], iteration: int,
                seed: int) -> tuple[TrajOptState, IterationReport]:
        """Fit dynamics to the samples, adapt the step, and solve the KL-constrained LQR."""
        seconds: dict[str, float] = {}
        priors, dynamics, costs, sample_cost = fit_local_models(self.fitter, self.task, state.priors, samples,
                                                                seed, iteration, seconds)
        started = time.perf_counter()
        step_mult = state.step_mult
        if state.last is not None:
            step_mult = self.adapted_step_mult(state, dynamics, costs)
        targets = kl_target(step_mult, self.task.agent.T, self.config.step_size)
        result = self.config.lqr.solve(dynamics, costs, state.controllers, targets, state.eta)
        seconds["cstep"] = time.perf_counter() - started

        new_state = TrajOptState(
            controllers=tuple(result.controllers), eta=result.eta, step_mult=step_mult, priors=priors,
            last=LastIteration(controllers=state.controllers, dynamics=dynamics, costs=tuple(costs)))
        metrics = {"kl": result.kl.tolist(), "kl_target": targets.tolist(), "eta": result.eta.tolist(),
                   "step_mult": np.asarray(step_mult).tolist(),
                   "cstep_backward_passes": np.asarray(result.backward_passes).tolist()}
        return new_state, IterationReport(sample_cost=sample_cost, metrics=metrics, seconds=seconds)

    def adapted_step_mult(self, state: TrajOptState, dynamics, costs) -> np.ndarray:
        """Rescale the step from predicted versus actual improvement of the last C-step."""
        return controller_step_mult(state.last, state.controllers, dynamics, costs, state.step_mult,
                                    self.config.step_size)

    # -- checkpoints -------------------------------------------------------------------------------------

    def save_checkpoint(self, state: TrajOptState, folder: Path) -> None:
        write_state(folder, *self.state_to_arrays(state))

    def load_checkpoint(self, folder: Path) -> TrajOptState:
        return self.state_from_arrays(*read_state(folder))

    def state_to_arrays(self, state: TrajOptState) -> tuple[dict[str, np.ndarray], dict]:
        arrays: dict[str, np.ndarray] = {"eta": state.eta, "step_mult": np.asarray(state.step_mult)}
        arrays.update(controllers_to_arrays(state.controllers, "controller"))
        arrays.update(priors_to_arrays(state.priors, "prior"))
        if state.last is not None:
            arrays.update(controllers_to_arrays(state.last.controllers, "last/controller"))
            arrays.update(dynamics_to_arrays(state.last.dynamics, "last/dynamics"))
            arrays.update(quadratic_costs_to_arrays(state.last.costs, "last/cost"))
        meta = {"algorithm": self.name, "n_conditions": self.n_conditions, "n_priors": len(state.priors),
                "has_last": state.last is not None}
        return arrays, meta

    def state_from_arrays(self, arrays: dict[str, np.ndarray], meta: dict) -> TrajOptState:
        if meta.get("algorithm") != self.name:
            raise UserError(f"checkpoint is from algorithm {meta.get('algorithm')!r}, not {self.name!r}")
        M = self.n_conditions
        if meta.get("n_conditions") != M:
            raise UserError(f"checkpoint has {meta.get('n_conditions')} conditions, the task has {M}")
        agent = self.task.agent
        shape = (agent.T, agent.dU, agent.layout.dim)
        controllers = controllers_from_arrays(arrays, "controller", M, shape)
        priors = priors_from_arrays(arrays, "prior", int(meta.get("n_priors", M)), self.config.dynamics)
        last = None
        if meta.get("has_last"):
            last = LastIteration(controllers=controllers_from_arrays(arrays, "last/controller", M, shape),
                                 dynamics=dynamics_from_arrays(arrays, "last/dynamics", M),
                                 costs=quadratic_costs_from_arrays(arrays, "last/cost", M))
        eta = require(arrays, "eta", (M,))
        step_mult = require(arrays, "step_mult", (M,))
        return TrajOptState(controllers=controllers, eta=eta, step_mult=step_mult, priors=priors, last=last)
