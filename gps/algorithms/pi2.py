"""PI²: model-free local controllers, each step's open-loop term and covariance re-estimated from the
iteration's samples weighted by their costs-to-go (:mod:`gps.traj_opt.path_integral`).

PI² keeps the local-controller layer's controllers and checkpoint scheme but fits no dynamics: the
feedback gains K of the initial controllers are kept, and only k and Σ learn, per time step, from the
softmax of the samples' negative costs-to-go at the temperature whose weights are ``kl_bound`` nats
from uniform (the reference code's ``traj_opt_pi2``). Of ``local`` only ``initial_controller`` is used.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from gps.algorithms.base import IterationReport
from gps.algorithms.local_algorithm import ControllersState, LocalControllerAlgorithm
from gps.algorithms.local_controllers import (LocalControllerConfig, LocalControllerState,
                                              sample_costs)
from gps.config import Config
from gps.controllers.linear_gaussian import LinearGaussianController
from gps.samples import SampleBatch
from gps.traj_opt.path_integral import PathIntegralConfig, PathIntegralResult, costs_to_go, open_loop_samples, pi2_update


@dataclass(frozen=True)
class PI2Config(Config):
    """Settings of PI².

    Args:
        local: the local controllers; PI² uses their ``initial_controller`` (its K is kept for good).
        pi2: the KL bound on the sample weights and the covariance rule.
    """

    local: LocalControllerConfig = field(default_factory=LocalControllerConfig)
    pi2: PathIntegralConfig = field(default_factory=PathIntegralConfig)


def pi2_metrics(results: list[PathIntegralResult]) -> dict:
    """Per condition: the weights' mean KL from uniform (nats), mean effective sample count, median η."""
    return {"pi2_weight_kl": [float(r.weight_kl.mean()) for r in results],
            "pi2_effective_samples": [float(r.effective_samples.mean()) for r in results],
            "pi2_temperature": [float(np.median(r.temperature)) for r in results]}


class PI2(LocalControllerAlgorithm):
    """PI² on each condition's time-varying linear-Gaussian controller, K fixed."""

    name = "pi2"
    config_class = PI2Config
    phases = "PI² update"

    def iterate(self, state: ControllersState, samples: list[SampleBatch], iteration: int,
                seed: int) -> tuple[ControllersState, IterationReport]:
        """Reweight each condition's samples by their costs-to-go and re-estimate k and Σ."""
        seconds: dict[str, float] = {}
        started = time.perf_counter()
        _, step_costs = sample_costs(self.task, samples, expand=False)
        seconds["cost"] = time.perf_counter() - started
        started = time.perf_counter()
        controllers, results = [], []
        for controller, batch, costs in zip(state.local.controllers, samples, step_costs):  # M small updates
            result = pi2_update(open_loop_samples(controller.k, controller.chol, batch.noise), costs_to_go(costs),
                                controller.k, controller.cov, self.config.pi2)
            controllers.append(LinearGaussianController.from_covariance(controller.K, result.k, result.cov))
            results.append(result)
        seconds["cstep"] = time.perf_counter() - started
        local = state.local
        new_state = ControllersState(local=LocalControllerState(controllers=tuple(controllers), eta=local.eta,
                                                        step_mult=local.step_mult, priors=local.priors))
        sample_cost = np.array([float(c.sum(axis=1).mean()) for c in step_costs])
        return new_state, IterationReport(sample_cost=sample_cost, metrics=pi2_metrics(results), seconds=seconds)

