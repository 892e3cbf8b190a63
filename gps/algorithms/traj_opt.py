"""TrajOpt: local linear-Gaussian controllers improved by KL-constrained LQR (KL to the previous controller).

On top of the shared local-controller layer (:mod:`gps.algorithms.local_controllers`) TrajOpt judges
each condition's step by its samples: a step whose samples got significantly worse is rejected (the
next C-step starts again from its reference), and a condition whose step multiplier collapses samples
its reference again with the initial exploration added.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from gps.algorithms.base import IterationReport
from gps.algorithms.local_algorithm import (ControllersState, LocalControllerAlgorithm, ReferenceSamples,
                                            reference_samples_from_arrays)
from gps.algorithms.local_controllers import LastCStep, LocalControllerConfig, LocalControllerState
from gps.algorithms.local_controllers import cstep_metrics
from gps.config import Config
from gps.controllers.linear_gaussian import LinearGaussianController
from gps.samples import SampleBatch
from gps.task import Task
from gps.traj_opt.step_size import rejected_step_mult


@dataclass(frozen=True)
class TrajOptConfig(Config):
    """Settings of trajectory-centric GPS (no global policy).

    Args:
        local: the local controllers: dynamics prior, LQR, step size, initial controllers, η and step
            multiplier at the first C-step.
    """

    local: LocalControllerConfig = field(default_factory=LocalControllerConfig)


#: TrajOpt's state: the local controllers and how their reference did on its samples.
TrajOptState = ControllersState


def keep_rejected(reference: LastCStep, samples: ReferenceSamples, last: LastCStep, last_samples: ReferenceSamples,
                  rejected: np.ndarray) -> tuple[LastCStep, ReferenceSamples]:
    """This C-step's reference: the sampled controllers with this iteration's models, except where the
    last step was rejected, which start again from the last C-step's reference, models and cost."""
    def pick(new, old):
        return tuple(o if r else n for n, o, r in zip(new, old, rejected))

    if not rejected.any():
        return reference, samples
    return (LastCStep(reference=pick(reference.reference, last.reference),
                      dynamics=pick(reference.dynamics, last.dynamics), costs=pick(reference.costs, last.costs)),
            kept_reference_samples(samples, last_samples, rejected))


def kept_reference_samples(samples: ReferenceSamples, last_samples: ReferenceSamples,
                           rejected: np.ndarray) -> ReferenceSamples:
    """``samples``, except where the last step was ``rejected``: the figures of the reference gone back to
    (``restarted`` is ``samples``')."""
    return ReferenceSamples(cost=np.where(rejected, last_samples.cost, samples.cost),
                            cost_se=np.where(rejected, last_samples.cost_se, samples.cost_se),
                            restarted=samples.restarted)


class TrajOpt(LocalControllerAlgorithm):
    """Trajectory optimisation with KL(p_new ‖ p_previous) ≤ ε, ε adapted from the model's predictions."""

    name = "traj_opt"
    config_class = TrajOptConfig
    phases = "dynamics, C-step"

    def __init__(self, config: TrajOptConfig, task: Task) -> None:
        super().__init__(config, task)
        self._exploration: list[np.ndarray] | None = None  # the initial controllers' covariances, on demand

    def iterate(self, state: TrajOptState, samples: list[SampleBatch], iteration: int,
                seed: int) -> tuple[TrajOptState, IterationReport]:
        """Fit dynamics to the samples, adapt the step, and solve the KL-constrained LQR."""
        seconds: dict[str, float] = {}
        local, config = state.local, self.config.local
        models = self.local.fit(local, samples, seed, iteration, seconds, sampled=local.controllers)
        dynamics, costs, sample_cost = models.fit.dynamics, models.costs, models.sample_cost
        started = time.perf_counter()
        step_mult = local.step_mult
        none = np.zeros(self.n_conditions, dtype=bool)
        rejected, restart = none, none
        reference = LastCStep(reference=local.controllers, dynamics=dynamics, costs=costs)
        reference_samples = ReferenceSamples(cost=sample_cost, cost_se=models.sample_cost_se, restarted=none)
        if local.last is not None:
            # A condition that just restarted took no C-step: there is nothing to adapt or judge.
            fresh = state.reference_samples.restarted
            step_mult = np.where(fresh, local.step_mult, self.local.adapted_step_mult(local, dynamics, costs))
            rejected = state.reference_samples.rejected(sample_cost, models.sample_cost_se, config.step_size)
            reference, reference_samples = keep_rejected(reference, reference_samples, local.last,
                                                         state.reference_samples, rejected)
            step_mult = np.where(rejected, rejected_step_mult(local.step_mult, config.step_size), step_mult)
            restart = (step_mult <= config.step_size.restart_step_mult) & ~fresh
        targets = self.local.kl_targets(step_mult)
        result = config.lqr.solve(reference.dynamics, reference.costs, reference.reference, targets, local.eta)
        seconds["cstep"] = time.perf_counter() - started
        if result.kept_reference:  # no step could be taken: try a smaller one next time
            kept = np.zeros(self.n_conditions, dtype=bool)
            kept[list(result.kept_reference)] = True
            step_mult = np.where(kept, rejected_step_mult(step_mult, config.step_size), step_mult)
        controllers = tuple(result.controllers)
        if restart.any():
            controllers = self.restarted(controllers, reference.reference, restart)
            step_mult = np.where(restart, config.initial_step_mult, step_mult)

        new_state = TrajOptState(
            local=LocalControllerState(controllers=controllers, eta=result.eta, step_mult=step_mult,
                                       priors=models.fit.priors, last=reference),
            reference_samples=dataclasses.replace(reference_samples, restarted=restart))
        metrics = {**cstep_metrics(models.fit, result.kl, targets, result.eta, step_mult, result.backward_passes,
                                   result.kept_reference),
                   "step_rejected": rejected.tolist(), "exploration_restarted": restart.tolist()}
        return new_state, IterationReport(sample_cost=sample_cost, metrics=metrics, seconds=seconds)

    def restarted(self, controllers, references, restart: np.ndarray) -> tuple[LinearGaussianController, ...]:
        """Where ``restart``: the reference controller again, its covariance widened by the initial
        exploration, so that the next models are fitted from samples that excite the system again."""
        if self._exploration is None:
            self._exploration = [c.cov for c in self.local.initial_controllers()]
        return tuple(LinearGaussianController.from_covariance(ref.K, ref.k, ref.cov + self._exploration[m])
                     if restart[m] else new for m, (new, ref) in enumerate(zip(controllers, references)))

    # -- checkpoints -------------------------------------------------------------------------------------

    def state_from_arrays(self, arrays: dict[str, np.ndarray], meta: dict) -> TrajOptState:
        """As the base reads them, except that a state after a C-step must have its reference samples."""
        local = self.local.from_arrays(arrays, meta.get("local"))
        reference_samples = None if local.last is None else reference_samples_from_arrays(arrays, self.n_conditions)
        return TrajOptState(local=local, reference_samples=reference_samples)
