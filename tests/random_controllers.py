"""Random linear-Gaussian controllers for the sampling tests: rollouts that move the arm far."""

from __future__ import annotations

import numpy as np

from gps.controllers.linear_gaussian import LinearGaussianController


def random_controllers(agent, rng, gain=0.05, sigma=5.0, count=None, cov_offset=0.5):
    """``count`` (default: one per condition) controllers with feedback gains N(0, gain²) on every
    state dimension, open-loop terms N(0, 2²) and covariance σ² I plus ``cov_offset`` in every entry;
    K then k drawn from ``rng`` for each controller in turn."""
    T, dU, dX = agent.T, agent.dU, agent.dX
    return [LinearGaussianController.from_covariance(
        K=rng.normal(scale=gain, size=(T, dU, dX)), k=rng.normal(scale=2.0, size=(T, dU)),
        cov=np.tile(np.eye(dU) * sigma**2, (T, 1, 1)) + cov_offset)
        for _ in range(count or agent.n_conditions)]
