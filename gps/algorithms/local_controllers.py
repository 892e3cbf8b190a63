"""The local-controller layer every algorithm nests: per-condition linear-Gaussian controllers, their
dynamics models and the KL step they may take.

TrajOpt, MDGPS, BADMM, PI² and PILQR all keep, per condition i of M, a time-varying linear-Gaussian controller
p_i(u | x) (K: (T, dU, dX)), a GMM dynamics prior, the last C-step's multiplier η_i and a step
multiplier s_i; each iteration they fit local models to the samples and solve a KL-constrained LQR
with bound Σ_t KL ≤ base_kl_step · s_i · T against a reference controller. This module holds what
they share:

* :class:`LocalControllerConfig` — the dynamics prior, the LQR, the step size, the initial
  controllers, η and s at the first C-step (``algorithm.local.*`` in overrides);
* :class:`LocalControllerState` — controllers, η, s, priors and the last C-step's reference, models
  and costs (:class:`LastCStep`), a value replaced each iteration;
* :class:`LocalControllers` — the layer's operations on that state: the initial state, the model fit
  (:class:`DynamicsFitter`, checked against the sampled controllers), the KL targets, the
  per-condition step adaptation from predicted versus actual improvement (:func:`cost_estimates`),
  and the one checkpoint scheme (:meth:`LocalControllers.to_arrays` / :meth:`LocalControllers.from_arrays`).

What differs between algorithms — the reference the C-step is constrained to (the previous controller
or the linearised global policy), step rejection, the global policy, BADMM's dual — stays in their
own modules.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Mapping, Sequence

import numpy as np

from gps.algorithms.checkpoint import (controllers_from_arrays, controllers_to_arrays, dynamics_from_arrays,
                                       dynamics_to_arrays, priors_from_arrays, priors_to_arrays,
                                       quadratic_costs_from_arrays, quadratic_costs_to_arrays, stored_array)
from gps.algorithms.initial import InitialControllerConfig, initial_controllers
from gps.checks import positive
from gps.config import Config
from gps.controllers.linear_gaussian import LinearGaussianController
from gps.costs.base import QuadraticCost, cost_value
from gps.dynamics.fit import fit_joint
from gps.dynamics.linear_gaussian import LinearGaussianDynamics
from gps.dynamics.physics_prior import PhysicsLinearisation
from gps.dynamics.prior import DynamicsPrior, DynamicsPriorConfig
from gps.errors import UserError
from gps.samples import SampleBatch
from gps.task import LinearisesDynamics, Task
from gps.traj_opt.batch import ControllerBatch, CostBatch, DynamicsBatch
from gps.traj_opt.dual import KLConstrainedLQR
from gps.traj_opt.forward import expected_cost, forward_pass
from gps.traj_opt.model_check import model_spread_ratio
from gps.traj_opt.step_size import StepSizeConfig, adapt_step_mult, kl_target


# -- configuration -------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LocalControllerConfig(Config):
    """Settings of the local controllers, shared by every algorithm (``algorithm.local`` in overrides).

    Args:
        dynamics: the GMM dynamics prior and regression settings.
        lqr: the KL-constrained LQR and its dual search on η.
        step_size: KL step per time step (nats) and its adaptation bounds.
        initial_controller: how the first controllers are built.
        initial_eta: η warm start at the first C-step (> 0).
        initial_step_mult: step multiplier at the first C-step (> 0).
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
        super().__post_init__()
        positive("LocalControllerConfig.initial_eta", self.initial_eta)
        positive("LocalControllerConfig.initial_step_mult", self.initial_step_mult)


# -- state ---------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LastCStep:
    """What the last C-step was solved on, per condition: what step adaptation needs next iteration.

    Args:
        reference: the controllers its KL bound was measured from (TrajOpt and BADMM: the previous
            controllers; MDGPS: the global policy linearised around the samples), K (T, dU, dX).
        dynamics: the models it was solved on.
        costs: the quadratic cost expansions it was solved on.
    """

    reference: tuple[LinearGaussianController, ...]
    dynamics: tuple[LinearGaussianDynamics, ...]
    costs: tuple[QuadraticCost, ...]


@dataclass(frozen=True)
class LocalControllerState:
    """The local controllers between iterations (a value, replaced each iteration).

    Args:
        controllers: one per condition: the last C-step's output (the initial ones before it).
        eta: (M,) the last C-step's multipliers (warm start of the next dual search).
        step_mult: (M,) step multipliers.
        priors: the dynamics priors, one per condition or a single shared one.
        last: what the last C-step was solved on; None before the first.
    """

    controllers: tuple[LinearGaussianController, ...]
    eta: np.ndarray
    step_mult: np.ndarray
    priors: tuple[DynamicsPrior, ...]
    last: LastCStep | None = None


# -- local models ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ModelFit:
    """What the dynamics fit of one iteration produced, per condition.

    Args:
        priors: the updated priors (one per condition, or one shared).
        dynamics: the fitted models, one per condition.
        regularization: (M,) the ridge each model was conditioned with.
        spread_ratio: (M,) predicted over empirical state spread, the larger of the sampled controller's
            and the C-step reference's where both were checked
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
    (``DynamicsPriorConfig.max_model_spread``, up to ``max_regularization``). Given the C-step's
    reference controllers too (MDGPS's linearised policies) and ``check_under_reference``, the model
    must also keep their predicted spread within that multiple of the samples': the C-step's value
    function, its KL and the step rule's estimates are all computed under the reference, and a model
    that is stable along the samples can still diverge along the states a reference leads it to, so
    that no η short of ~1e4 meets the KL bound.

    Args:
        config: the prior and regression settings.
        per_condition: one prior per condition, or one shared.
        linearise: ``(X (T, dX), U (T, dU), condition) -> (F (T, dX, dX+dU), f (T, dX))``, the agent's
            linearised dynamics (``gps.task.LinearisesDynamics``), called around each condition's
            sample mean when the prior is ``"physics"`` or ``"gmm+physics"``; None otherwise.
    """

    def __init__(self, config: DynamicsPriorConfig, per_condition: bool,
                 linearise: Callable[[np.ndarray, np.ndarray, int], tuple[np.ndarray, np.ndarray]] | None = None
                 ) -> None:
        if config.uses_physics and linearise is None:
            raise ValueError(f"the dynamics prior {config.prior!r} needs the agent's linearised dynamics")
        self.config = config
        self.per_condition = per_condition
        self.linearise = linearise

    def empty_priors(self, n_conditions: int) -> tuple[DynamicsPrior, ...]:
        return tuple(DynamicsPrior(self.config) for _ in range(n_conditions if self.per_condition else 1))

    def fit(self, priors: tuple[DynamicsPrior, ...], samples: list[SampleBatch], seed: int, iteration: int,
            controllers: Sequence[LinearGaussianController] | None = None,
            references: Sequence[LinearGaussianController] | None = None) -> ModelFit:
        """New priors and dynamics from this iteration's samples.

        Args:
            controllers: the linear-Gaussian controllers the samples were drawn from (one per
                condition), to check each model against; None skips that check.
            references: the controllers the C-step will take as its reference (one per condition),
                checked against the same samples when ``config.check_under_reference``; None skips
                that check.
        """
        if not self.config.check_under_reference:
            references = None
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
        # One condition at a time: each has its own prior and its own ridge schedule.
        for m, (batch, prior) in enumerate(zip(samples, per_condition)):
            physics = None
            if self.config.uses_physics:  # around the iteration's mean trajectory
                physics = PhysicsLinearisation(*self.linearise(batch.X.mean(axis=0), batch.U.mean(axis=0), m))
            joint = fit_joint(batch.X, batch.U, prior, physics=physics)
            checked = [(c[m], under) for c, under in ((controllers, "the controller that drew them"),
                                                       (references, "the C-step's reference")) if c is not None]
            if not checked:
                dynamics.append(joint.dynamics(self.config.regularization))
                continue
            # The weakest ridge that explains the samples biases the model least, so stop at the first.
            best = None
            for level in self.config.ridge_schedule():
                model = joint.dynamics(level)
                spread, under = max(((model_spread_ratio(model, c, batch.X), under) for c, under in checked),
                                    key=lambda pair: _nan_low(pair[0]))
                if best is None or not spread >= best[2]:  # NaN (nothing to check against) is kept
                    best = (model, level, spread, under)
                if not spread > self.config.max_model_spread:
                    break
            model, ridge[m], ratio[m], under = best
            if ratio[m] > self.config.max_model_spread:
                warnings.append(f"condition {m}: the fitted dynamics predict {ratio[m]:.3g}x the state spread of "
                                f"their samples under {under} even with ridge {ridge[m]:g}")
            dynamics.append(model)
        return ModelFit(priors=priors, dynamics=tuple(dynamics), regularization=ridge, spread_ratio=ratio,
                        warnings=tuple(warnings))


def _nan_low(ratio: float) -> float:
    """Sort key: NaN (a check with nothing to compare against) below every ratio."""
    return float("-inf") if ratio != ratio else ratio


def _mixture_seed(seed: int, iteration: int, condition: int) -> int:
    return int(np.random.SeedSequence([seed, iteration, 1, condition]).generate_state(1)[0])


@dataclass(frozen=True)
class LocalModels:
    """Every algorithm's first step: the model fit and the cost expansions of the samples.

    Args:
        fit: priors, dynamics and their check.
        costs: the quadratic cost expansion of each condition's samples.
        sample_cost: (M,) mean total cost of each condition's samples.
        sample_cost_se: (M,) its standard error.
        step_costs: per condition, the cost of each sample at each step, (N, T) (what PI² weighs).
    """

    fit: ModelFit
    costs: tuple[QuadraticCost, ...]
    sample_cost: np.ndarray
    sample_cost_se: np.ndarray
    step_costs: tuple[np.ndarray, ...] = ()


def sample_costs(task: Task, samples: list[SampleBatch], expand: bool = True
                 ) -> tuple[list[QuadraticCost] | None, list[np.ndarray]]:
    """Per condition: the quadratic cost expansion and the cost l of each sample at each step, (N, T).

    Args:
        expand: False skips the derivatives (a model-free update needs the values alone); the
            expansions are then None.
    """
    if not expand:
        return None, [cost_value(task.cost, batch) for batch in samples]
    quadratic, per_step = [], []
    for batch in samples:
        expansion = task.cost.evaluate(batch)
        quadratic.append(QuadraticCost.from_expansion(expansion, batch.X, batch.U))
        per_step.append(expansion.l)
    return quadratic, per_step


def sample_cost_totals(task: Task, samples: list[SampleBatch]) -> tuple[list[QuadraticCost], list[np.ndarray]]:
    """Per condition: the quadratic cost expansion and the total cost of each sample, (N,)."""
    quadratic, per_step = sample_costs(task, samples)
    return quadratic, [l.sum(axis=1) for l in per_step]


def standard_errors(totals: Sequence[np.ndarray]) -> np.ndarray:
    """(M,) standard error of each condition's mean total cost (0 with a single sample)."""
    return np.array([float(t.std(ddof=1) / np.sqrt(t.size)) if t.size > 1 else 0.0 for t in totals])


#: η at or above this means a C-step's KL bound, not its cost, set the new controller.
LARGE_ETA = 1e4


def model_and_cstep_metrics(fit: ModelFit, kept_reference: Mapping[int, str], eta: np.ndarray,
                            kl_target: np.ndarray) -> dict:
    """What every algorithm records of its model fit and C-step: the fit's per-condition figures, and
    ``warnings`` (only when there are any) for models that failed their check, for conditions whose
    C-step kept its reference controller and for conditions whose η (M,) reached ``LARGE_ETA``: their
    KL bound (``kl_target``, (M,) nats) is far tighter than their cost pulls, so the controller barely
    leaves its reference (for a GPS algorithm, the linearised global policy) wherever that leads."""
    warnings = list(fit.warnings) + [f"condition {m}: kept its reference controller: {reason}"
                                     for m, reason in sorted(kept_reference.items())]
    eta, kl_target = np.asarray(eta, dtype=np.float64), np.asarray(kl_target, dtype=np.float64)
    warnings += [f"condition {m}: η {eta[m]:.3g} >= {LARGE_ETA:g}: its KL bound of {kl_target[m]:.3g} nats, not its "
                 f"cost, sets its controller, which stays at its reference" for m in np.flatnonzero(eta >= LARGE_ETA)
                 if m not in kept_reference]
    return {**fit.metrics(), **({"warnings": warnings} if warnings else {})}


def cstep_metrics(fit: ModelFit, kl: np.ndarray, kl_target: np.ndarray, eta: np.ndarray, step_mult: np.ndarray,
                  backward_passes: np.ndarray, kept_reference: Mapping[int, str]) -> dict:
    """An iteration's C-step record, per condition (M,): the KL reached (``kl``, nats) and its bound
    (``kl_target``), η, the step multiplier, the LQR's backward passes, and the model fit's figures
    and warnings (:func:`model_and_cstep_metrics`)."""
    return {"kl": np.asarray(kl).tolist(), "kl_target": np.asarray(kl_target).tolist(),
            "eta": np.asarray(eta).tolist(), "step_mult": np.asarray(step_mult).tolist(),
            "cstep_backward_passes": np.asarray(backward_passes).tolist(),
            **model_and_cstep_metrics(fit, kept_reference, eta, kl_target)}


# -- step adaptation ---------------------------------------------------------------------------------------------


def laplace_costs(dynamics: Sequence[LinearGaussianDynamics], controllers: Sequence[LinearGaussianController],
                  costs: Sequence[QuadraticCost]) -> np.ndarray:
    """Expected total cost (M,) of each controller under linear-Gaussian dynamics and a quadratic cost."""
    marginals = forward_pass(DynamicsBatch.stack(dynamics), ControllerBatch.stack(controllers))
    return expected_cost(marginals, CostBatch.stack(costs))


@dataclass(frozen=True)
class CostEstimates:
    """Laplace estimates of the expected total cost, (M,) each, that the step adaptation compares.

    Args:
        previous: the last C-step's reference under the last models and costs.
        predicted: the last C-step's output under the same (what it promised).
        actual: this iteration's controllers under this iteration's models and costs (what came).
    """

    previous: np.ndarray
    predicted: np.ndarray
    actual: np.ndarray


def cost_estimates(last: LastCStep, solved: Sequence[LinearGaussianController],
                   dynamics: Sequence[LinearGaussianDynamics], costs: Sequence[QuadraticCost],
                   achieved: Sequence[LinearGaussianController] | None = None) -> CostEstimates:
    """The estimates of :class:`CostEstimates`.

    Args:
        last: what the last C-step was solved on.
        solved: the last C-step's output controllers.
        dynamics, costs: this iteration's models and cost expansions.
        achieved: the controllers whose actual cost is measured (MDGPS: the policy linearised now);
            None: ``solved``.
    """
    previous = laplace_costs(last.dynamics, last.reference, last.costs)
    predicted = laplace_costs(last.dynamics, solved, last.costs)
    actual = laplace_costs(dynamics, solved if achieved is None else achieved, costs)
    return CostEstimates(previous=previous, predicted=predicted, actual=actual)


# -- the layer -----------------------------------------------------------------------------------------------------


class LocalControllers:
    """The local-controller layer of one algorithm on one task: operations on a
    :class:`LocalControllerState`; it keeps no state of its own."""

    def __init__(self, config: LocalControllerConfig, task: Task) -> None:
        self.config = config
        self.task = task
        self.n_conditions = task.agent.n_conditions
        linearise = None
        if config.dynamics.uses_physics:
            if not isinstance(task.agent, LinearisesDynamics):
                raise UserError(f"algorithm.local.dynamics.prior = {config.dynamics.prior!r} needs an agent that "
                                f"linearises its own dynamics (gps.task.LinearisesDynamics); "
                                f"{type(task.agent).__name__} does not")
            linearise = task.agent.linearise_dynamics
        self.fitter = DynamicsFitter(config.dynamics, config.prior_per_condition, linearise)

    @property
    def controller_shape(self) -> tuple[int, int, int]:
        """(T, dU, dX) of every controller's gains K."""
        agent = self.task.agent
        return agent.T, agent.dU, agent.layout.dim

    def initial_controllers(self) -> tuple[LinearGaussianController, ...]:
        """One initial controller per condition, from ``initial_controller``."""
        return initial_controllers(self.config.initial_controller, self.task)

    def initial_state(self) -> LocalControllerState:
        """The initial controllers, η and step multiplier, and empty priors."""
        M = self.n_conditions
        return LocalControllerState(controllers=self.initial_controllers(), eta=np.full(M, self.config.initial_eta),
                                    step_mult=np.full(M, self.config.initial_step_mult),
                                    priors=self.fitter.empty_priors(M))

    def fit(self, state: LocalControllerState, samples: list[SampleBatch], seed: int, iteration: int,
            seconds: dict[str, float], sampled: Sequence[LinearGaussianController] | None,
            references: Sequence[LinearGaussianController] | None = None) -> LocalModels:
        """Priors and dynamics from this iteration's samples, then their cost expansions.

        Args:
            sampled: the controllers the samples came from, to check each model against; None (samples
                of a global policy) skips that check.
            references: the C-step's reference controllers where they are not ``sampled`` (MDGPS's
                linearised policies), checked against the same samples with
                ``check_under_reference``; None skips that check.
            seconds: receives ``dynamics`` and ``cost``, seconds each.
        """
        started = time.perf_counter()
        fit = self.fitter.fit(state.priors, samples, seed, iteration, sampled, references)
        seconds["dynamics"] = time.perf_counter() - started
        started = time.perf_counter()
        costs, per_step = sample_costs(self.task, samples)
        totals = [l.sum(axis=1) for l in per_step]
        seconds["cost"] = time.perf_counter() - started
        return LocalModels(fit=fit, costs=tuple(costs), sample_cost=np.array([float(t.mean()) for t in totals]),
                           sample_cost_se=standard_errors(totals), step_costs=tuple(per_step))

    def kl_targets(self, step_mult: np.ndarray) -> np.ndarray:
        """(M,) the C-step's bounds on Σ_t KL, nats: base_kl_step · step_mult · T."""
        return kl_target(step_mult, self.task.agent.T, self.config.step_size)

    def adapted_step_mult(self, state: LocalControllerState, dynamics: Sequence[LinearGaussianDynamics],
                          costs: Sequence[QuadraticCost],
                          achieved: Sequence[LinearGaussianController] | None = None) -> np.ndarray:
        """(M,) each condition's next step multiplier from its own predicted versus actual improvement
        (:func:`cost_estimates`; ``state.last`` must be set)."""
        estimates = cost_estimates(state.last, state.controllers, dynamics, costs, achieved)
        return adapt_step_mult(state.step_mult, estimates.previous, estimates.predicted, estimates.actual,
                               self.config.step_size)

    # -- the checkpoint scheme ----------------------------------------------------------------------------

    def to_arrays(self, state: LocalControllerState, prefix: str = "local/") -> tuple[dict[str, np.ndarray], dict]:
        """``state`` as named plain arrays (every key under ``prefix``) and JSON metadata."""
        arrays: dict[str, np.ndarray] = {f"{prefix}eta": np.asarray(state.eta, dtype=np.float64),
                                         f"{prefix}step_mult": np.asarray(state.step_mult, dtype=np.float64)}
        arrays.update(controllers_to_arrays(state.controllers, f"{prefix}controller"))
        arrays.update(priors_to_arrays(state.priors, f"{prefix}prior"))
        if state.last is not None:
            arrays.update(controllers_to_arrays(state.last.reference, f"{prefix}last/reference"))
            arrays.update(dynamics_to_arrays(state.last.dynamics, f"{prefix}last/dynamics"))
            arrays.update(quadratic_costs_to_arrays(state.last.costs, f"{prefix}last/cost"))
        meta = {"n_conditions": len(state.controllers), "n_priors": len(state.priors),
                "has_last": state.last is not None}
        return arrays, meta

    def from_arrays(self, arrays: Mapping[str, np.ndarray], meta: object,
                    prefix: str = "local/") -> LocalControllerState:
        """Inverse of :meth:`to_arrays`, checked against this task; a mismatch is a ``UserError``."""
        if not isinstance(meta, dict):
            raise UserError("checkpoint metadata has no local-controller entry")
        M = self.n_conditions
        if meta.get("n_conditions") != M:
            raise UserError(f"checkpoint has {meta.get('n_conditions')} conditions, the task has {M}")
        n_priors = M if self.config.prior_per_condition else 1
        if meta.get("n_priors") != n_priors:
            raise UserError(f"checkpoint has {meta.get('n_priors')} dynamics prior(s), this config needs {n_priors}")
        shape = self.controller_shape
        last = None
        if meta.get("has_last"):
            last = LastCStep(reference=controllers_from_arrays(arrays, f"{prefix}last/reference", M, shape),
                             dynamics=dynamics_from_arrays(arrays, f"{prefix}last/dynamics", M),
                             costs=quadratic_costs_from_arrays(arrays, f"{prefix}last/cost", M))
        return LocalControllerState(controllers=controllers_from_arrays(arrays, f"{prefix}controller", M, shape),
                                    eta=stored_array(arrays, f"{prefix}eta", (M,)),
                                    step_mult=stored_array(arrays, f"{prefix}step_mult", (M,)),
                                    priors=priors_from_arrays(arrays, f"{prefix}prior", n_priors),
                                    last=last)
