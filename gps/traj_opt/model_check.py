"""Does a fitted model explain the samples it was fitted on? The test behind the ridge fallback.

Per-step regression from a handful of samples leaves directions the samples do not excite (the
end-effector coordinates off the joint-space manifold, for one) to the prior and the ridge; a weak
ridge there can give gains whose closed loop grows by a factor 2 per step in the model while the real
system stays put. Every later computation — the C-step's value function, its KL, the step size's
Laplace estimates — then works on a state distribution that is off by twenty orders of magnitude
(the Berkeley code's "no PD solution even for very large η"). The symptom is cheap to see: run the
controller that produced the samples through the model and compare the predicted spread of the
states with the spread the samples actually show.
"""

from __future__ import annotations

import numpy as np

from gps.controllers.linear_gaussian import LinearGaussianController
from gps.dynamics.linear_gaussian import LinearGaussianDynamics
from gps.traj_opt.batch import ControllerBatch, DynamicsBatch
from gps.traj_opt.errors import TrajOptError
from gps.traj_opt.forward import forward_pass


def model_spread_ratio(dynamics: LinearGaussianDynamics, controller: LinearGaussianController,
                       X: np.ndarray) -> float:
    """Predicted over empirical spread of the states of the controller that produced ``X``.

    ratio = Σ_t [tr Σ̂_t + ‖μ̂_t − x̄_t‖²] / Σ_t tr S_t, where (μ̂_t, Σ̂_t) are the model's state
    marginals under ``controller``, x̄_t and S_t (unbiased) the samples' mean and covariance. A model
    that explains its data gives about 1 (under 1 where the prior smooths the noise); an unstable fit
    gives 10² to 10³⁰. The units of the state dimensions mix, so the figure is dominated by the
    largest-variance dimensions (joint velocities on an arm), which is where blow-ups show first.

    Args:
        dynamics: the fitted model, F (T, dX, dX+dU).
        controller: the controller the samples were drawn from, K (T, dU, dX).
        X: the samples' states, (N, T, dX), N ≥ 2.
    Returns:
        The ratio (inf for a model whose prediction overflows or is not finite); NaN when N < 2 or the
        samples show no spread, which no model can be checked against.
    """
    X = np.asarray(X, dtype=np.float64)
    N, T, dX = X.shape
    empirical = ((X - X.mean(axis=0)) ** 2).sum() / max(N - 1, 1)
    if N < 2 or not empirical > 0:
        return float("nan")
    try:
        dynamics_batch = DynamicsBatch.stack([dynamics])
    except TrajOptError:
        return float("inf")
    with np.errstate(over="ignore", invalid="ignore"):
        marginals = forward_pass(dynamics_batch, ControllerBatch.stack([controller]))
        mean = marginals.mean[0, :, :dX]
        predicted = (np.trace(marginals.cov[0, :, :dX, :dX], axis1=-2, axis2=-1).sum()
                     + ((mean - X.mean(axis=0)) ** 2).sum())
    return float(predicted / empirical) if np.isfinite(predicted) else float("inf")
