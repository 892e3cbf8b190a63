"""TrajOpt: local linear-Gaussian controllers improved by KL-constrained LQR (KL to the previous controller)."""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from gps.algorithms.base import IterationReport
from gps.algorithms.checkpoint import (controllers_from_arrays, controllers_to_arrays, dynamics_from_arrays,
                                       dynamics_to_arrays, priors_from_arrays, priors_to_arrays,
                                       quadratic_costs_from_arrays, quadratic_costs_to_arrays, read_state,
                                       require, write_state)
from gps.algorithms.initial import InitialControllerConfig, initial_controllers
from gps.controllers.linear_gaussian import LinearGaussianController
from gps.costs.base import QuadraticCost
from gps.dynamics.fit import fit_joint
from gps.dynamics.linear_gaussian import LinearGaussianDynamics
from gps.dynamics.prior import DynamicsPrior, DynamicsPriorConfig
from gps.errors import UserError
from gps.samples import SampleBatch
from gps.task import Task
from gps.traj_opt.batch import ControllerBatch, CostBatch, DynamicsBatch
from gps.traj_opt.dual import KLConstrainedLQR
from gps.traj_opt.forward import expected_cost, forward_pass
from gps.traj_opt.model_check import model_spread_ratio
from gps.traj_opt.step_size import (StepSizeConfig, adapt_step_mult, kl_target, rejected_step_mult,
                                   rejected_steps)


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
    """The last C-step's reference, per condition: what step adaptation and step rejection need.

    Args:
        controllers: the reference controllers the last C-step started from (the ones sampled at the
            last iteration, or the ones kept when its step was rejected).
        dynamics: the models that C-step was solved on.
        costs: the cost expansions it was solved on.
        sample_cost: (M,) mean total cost of the reference controllers' samples; None in checkpoints
            written before step rejection existed (nothing is rejected then).
        sample_cost_se: (M,) its standard error (None with ``sample_cost``).
        restarted: (M,) bool, conditions whose last iteration restarted exploration instead of a C-step
            (their next step is neither adapted nor judged); None: none.
    """

    controllers: tuple[LinearGaussianController, ...]
    dynamics: tuple[LinearGaussianDynamics, ...]
    costs: tuple[QuadraticCost, ...]
    sample_cost: np.ndarray | None = None
    sample_cost_se: np.ndarray | None = None
    restarted: np.ndarray | None = None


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


def keep_rejected(reference: LastIteration, last: LastIteration, rejected: np.ndarray) -> LastIteration:
    """This C-step's reference: the sampled controllers with this iteration's models, except where the
    last step was rejected, which start again from the last C-step's reference, models and cost."""
    def pick(new, old):
        return tuple(o if r else n for n, o, r in zip(new, old, rejected))

    if not rejected.any():
        return reference
    return LastIteration(controllers=pick(reference.controllers, last.controllers),
                         dynamics=pick(reference.dynamics, last.dynamics), costs=pick(reference.costs, last.costs),
                         sample_cost=np.where(rejected, last.sample_cost, reference.sample_cost),
                         sample_cost_se=np.where(rejected, last.sample_cost_se, reference.sample_cost_se))


def model_and_cstep_metrics(fit: "ModelFit", kept_reference: dict[int, str]) -> dict:
    """What every algorithm records of its model fit and C-step: the fit's per-condition figures, and
    ``warnings`` (only when there are any) for models that failed their check and for conditions
    whose C-step kept its reference controller."""
    warnings = list(fit.warnings) + [f"condition {m}: kept its reference controller: {reason}"
                                     for m, reason in sorted(kept_reference.items())]
    return {**fit.metrics(), **({"warnings": warnings} if warnings else {})}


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


def sample_cost_totals(task: Task, samples: list[SampleBatch]) -> tuple[list[QuadraticCost], list[np.ndarray]]:
    """Per condition: the quadratic cost expansion and the total cost of each sample, (N,)."""
    quadratic, totals = [], []
    for batch in samples:
        expansion = task.cost.evaluate(batch)
        quadratic.append(QuadraticCost.from_expansion(expansion, batch.X, batch.U))
        totals.append(expansion.l.sum(axis=1))
    return quadratic, totals


def sample_costs(task: Task, samples: list[SampleBatch]):
    """Per condition: the quadratic cost expansion and the mean total cost of the samples."""
    quadratic, totals = sample_cost_totals(task, samples)
    return quadratic, np.array([float(t.mean()) for t in totals])


def standard_errors(totals: Sequence[np.ndarray]) -> np.ndarray:
    """(M,) standard error of each condition's mean total cost (0 with a single sample)."""
    return np.array([float(t.std(ddof=1) / np.sqrt(t.size)) if t.size > 1 else 0.0 for t in totals])


@dataclass(frozen=True)
class ModelFit:
    """What the dynamics fit of one iteration produced, per condition.

    Args:
        priors: the updated priors (one per condition, or one shared).
        dynamics: the fitted models, one per condition.
        regularization: (M,) the ridge each model was conditioned with.
        spread_ratio: (M,) predicted over empirical state spread of the sampled controller
            (:func:`gps.traj_opt.model_check.model_spread_ratio`); NaN where not checked.
        warnings: one line per condition whose model failed the check even at the strongest ridge.
    """

    priors: tuple[DynamicsPrior, ...]
    dynamics: tuple[LinearGaussianDynamics, ...]
    regularization: np.ndarray
    spread_ratio: np.ndarray
    warnings: tuple[str, ...] = ()

    def metrics(self) -> dict:
        """Per-condition figures for ``metrics.jsonl`` (None where a model was not checked)."""
        return {"dynamics_regularization": self.regularization.tolist(),
                "model_spread": [float(r) if np.isfinite(r) else None for r in self.spread_ratio]}


class DynamicsFitter:
    """Updates the GMM priors with new samples and fits per-condition dynamics.

    Given the controllers that produced the samples, each model is checked against its samples and
    refitted with a ten times stronger ridge while it predicts far more state spread than they show
    (``DynamicsPriorConfig.max_model_spread``, up to ``max_regularization``).
    """

    def __init__(self, config: DynamicsPriorConfig, per_condition: bool) -> None:
        self.config = config
        self.per_condition = per_condition

    def empty_priors(self, n_conditions: int) -> tuple[DynamicsPrior, ...]:
        return tuple(DynamicsPrior(self.config) for _ in range(n_conditions if self.per_condition else 1))

    def fit(self, priors: tuple[DynamicsPrior, ...], samples: list[SampleBatch], seed: int, iteration: int,
            controllers: Sequence[LinearGaussianController] | None = None) -> ModelFit:
        """New priors and dynamics from this iteration's samples.

        Args:
            controllers: the linear-Gaussian controllers the samples were drawn from (one per
                condition), to check each model against; None skips the check.
        """
        if self.per_condition:
            priors = tuple(prior.update(batch.X, batch.U, seed=_mixture_seed(seed, iteration, m))
                           for m, (prior, batch) in enumerate(zip(priors, samples)))
            per_condition = priors
        else:
            X = np.concatenate([batch.X for batch in samples])
            U = np.concatenate([batch.U for batch in samples])
            priors = (priors[0].update(X, U, seed=_mixture_seed(seed, iteration, 0)),)
            per_condition = priors * len(samples)
        M = len(samples)
        dynamics, warnings = [], []
        ridge, ratio = np.full(M, self.config.regularization), np.full(M, np.nan)
        for m, (batch, prior) in enumerate(zip(samples, per_condition)):
            joint = fit_joint(batch.X, batch.U, prior)
            if controllers is None:
                dynamics.append(joint.dynamics(self.config.regularization))
                continue
            # The weakest ridge that explains the samples biases the model least, so stop at the first.
            best = None
            for level in self.config.ridge_schedule():
                model = joint.dynamics(level)
                spread = model_spread_ratio(model, controllers[m], batch.X)
                if best is None or not spread >= best[2]:  # NaN (nothing to check against) is kept
                    best = (model, level, spread)
                if not spread > self.config.max_model_spread:
                    break
            model, ridge[m], ratio[m] = best
            if ratio[m] > self.config.max_model_spread:
                warnings.append(f"condition {m}: the fitted dynamics predict {ratio[m]:.3g}x the state spread of "
                                f"their samples even with ridge {ridge[m]:g}")
            dynamics.append(model)
        return ModelFit(priors=priors, dynamics=tuple(dynamics), regularization=ridge, spread_ratio=ratio,
                        warnings=tuple(warnings))


@dataclass(frozen=True)
class LocalModels:
    """Every algorithm's first step: the model fit and the cost expansions of the samples.

    Args:
        fit: priors, dynamics and their check.
        costs: the quadratic cost expansion of each condition's samples.
        sample_cost: (M,) mean total cost of each condition's samples.
        sample_cost_se: (M,) its standard error.
    """

    fit: ModelFit
    costs: list[QuadraticCost]
    sample_cost: np.ndarray
    sample_cost_se: np.ndarray


def fit_local_models(fitter: DynamicsFitter, task: Task, priors, samples: list[SampleBatch], seed: int,
                     iteration: int, seconds: dict[str, float],
                     controllers: Sequence[LinearGaussianController] | None = None) -> LocalModels:
    """What every algorithm fits first: priors and dynamics (checked against ``controllers``, those
    that produced the samples, when given), then the cost expansions.

    Records ``seconds["dynamics"]`` and ``seconds["cost"]``.
    """
    started = time.perf_counter()
    fit = fitter.fit(priors, samples, seed, iteration, controllers)
    seconds["dynamics"] = time.perf_counter() - started
    started = time.perf_counter()
    costs, totals = sample_cost_totals(task, samples)
    seconds["cost"] = time.perf_counter() - started
    return LocalModels(fit=fit, costs=costs, sample_cost=np.array([float(t.mean()) for t in totals]),
                       sample_cost_se=standard_errors(totals))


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
        self._exploration: list[np.ndarray] | None = None  # the initial controllers' covariances, on demand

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
        local = fit_local_models(self.fitter, self.task, state.priors, samples, seed, iteration, seconds,
                                 controllers=state.controllers)
        priors, dynamics, costs, sample_cost = local.fit.priors, local.fit.dynamics, local.costs, local.sample_cost
        started = time.perf_counter()
        step_mult = state.step_mult
        rejected = np.zeros(self.n_conditions, dtype=bool)
        reference = LastIteration(controllers=state.controllers, dynamics=dynamics, costs=tuple(costs),
                                  sample_cost=sample_cost, sample_cost_se=local.sample_cost_se)
        restart = np.zeros(self.n_conditions, dtype=bool)
        if state.last is not None:
            # A condition that just restarted took no C-step: there is nothing to adapt or judge.
            fresh = np.zeros(self.n_conditions, dtype=bool) if state.last.restarted is None else state.last.restarted
            step_mult = np.where(fresh, state.step_mult, self.adapted_step_mult(state, dynamics, costs))
            rejected = rejected_steps(sample_cost, local.sample_cost_se, state.last.sample_cost,
                                      state.last.sample_cost_se, self.config.step_size) & ~fresh
            reference = keep_rejected(reference, state.last, rejected)
            step_mult = np.where(rejected, rejected_step_mult(state.step_mult, self.config.step_size), step_mult)
            restart = (step_mult <= self.config.step_size.restart_step_mult) & ~fresh
        targets = kl_target(step_mult, self.task.agent.T, self.config.step_size)
        result = self.config.lqr.solve(reference.dynamics, reference.costs, reference.controllers, targets,
                                       state.eta)
        seconds["cstep"] = time.perf_counter() - started
        if result.kept_reference:  # no step could be taken: try a smaller one next time
            kept = np.zeros(self.n_conditions, dtype=bool)
            kept[list(result.kept_reference)] = True
            step_mult = np.where(kept, rejected_step_mult(step_mult, self.config.step_size), step_mult)
        controllers = tuple(result.controllers)
        if restart.any():
            controllers = self.restarted(controllers, reference.controllers, restart)
            step_mult = np.where(restart, self.config.initial_step_mult, step_mult)
            reference = dataclasses.replace(reference, restarted=restart)

        new_state = TrajOptState(controllers=controllers, eta=result.eta, step_mult=step_mult,
                                 priors=priors, last=reference)
        metrics = {"kl": result.kl.tolist(), "kl_target": targets.tolist(), "eta": result.eta.tolist(),
                   "step_mult": np.asarray(step_mult).tolist(), "step_rejected": rejected.tolist(),
                   "exploration_restarted": restart.tolist(),
                   "cstep_backward_passes": np.asarray(result.backward_passes).tolist(),
                   **model_and_cstep_metrics(local.fit, result.kept_reference)}
        return new_state, IterationReport(sample_cost=sample_cost, metrics=metrics, seconds=seconds)

    def restarted(self, controllers, references, restart: np.ndarray) -> tuple[LinearGaussianController, ...]:
        """Where ``restart``: the reference controller again, its covariance widened by the initial
        exploration, so that the next models are fitted from samples that excite the system again."""
        if self._exploration is None:
            self._exploration = [c.cov for c in initial_controllers(self.config.initial_controller, self.task)]
        return tuple(LinearGaussianController.from_covariance(ref.K, ref.k, ref.cov + self._exploration[m])
                     if restart[m] else new for m, (new, ref) in enumerate(zip(controllers, references)))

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
            if state.last.sample_cost is not None:
                arrays["last/sample_cost"] = np.asarray(state.last.sample_cost, dtype=np.float64)
                arrays["last/sample_cost_se"] = np.asarray(state.last.sample_cost_se, dtype=np.float64)
            if state.last.restarted is not None:
                arrays["last/restarted"] = np.asarray(state.last.restarted, dtype=bool)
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
                                 costs=quadratic_costs_from_arrays(arrays, "last/cost", M),
                                 sample_cost=require(arrays, "last/sample_cost", (M,))
                                 if "last/sample_cost" in arrays else None,
                                 sample_cost_se=require(arrays, "last/sample_cost_se", (M,))
                                 if "last/sample_cost" in arrays else None,
                                 restarted=require(arrays, "last/restarted", (M,)).astype(bool)
                                 if "last/restarted" in arrays else None)
        eta = require(arrays, "eta", (M,))
        step_mult = require(arrays, "step_mult", (M,))
        return TrajOptState(controllers=controllers, eta=eta, step_mult=step_mult, priors=priors, last=last)
