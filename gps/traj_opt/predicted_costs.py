"""What the fitted model predicts each sample cost: PILQR's split of the sampled cost into the part the
LQR step optimises and the residual that PI² corrects (Chebotar et al. 2017, the reference code's
``approximated_cost``)."""

from __future__ import annotations

import numpy as np

from gps.controllers.linear_gaussian import LinearGaussianController
from gps.costs.base import QuadraticCost
from gps.dynamics.linear_gaussian import LinearGaussianDynamics


def predicted_step_costs(dynamics: LinearGaussianDynamics, controller: LinearGaussianController,
                         cost: QuadraticCost, x0: np.ndarray, noise: np.ndarray) -> np.ndarray:
    """The quadratic cost along each sample's path through the fitted model's mean dynamics, (N, T).

    Sample i is replayed from its own x_0 with its own exploration noise: u_t = K_t x_t + k_t + L_t ε_it,
    x_{t+1} = F_t [x_t; u_t] + f_t (no transition noise), and at every step the cost expansion the
    C-step optimises, 0.5 zᵀ C_t z + c_tᵀ z + const_t, is evaluated at z = [x_t; u_t]. Where the model
    is right this is the sample's cost; the difference is what the model gets wrong.

    Args:
        dynamics: F (T, dX, dX+dU), f (T, dX).
        controller: the controller the samples were drawn from.
        cost: the quadratic expansion, C (T, dX+dU, dX+dU).
        x0: (N, dX) the samples' initial states.
        noise: ε (N, T, dU), the samples' stored standard-normal noise.
    """
    N, T, dU = noise.shape
    dX = x0.shape[1]
    Z = np.empty((N, T, dX + dU))
    x = np.asarray(x0, dtype=np.float64)
    open_loop = controller.k[None] + np.einsum("tij,ntj->nti", controller.chol, noise)
    for t in range(T):  # the model's recursion; every sample at once
        u = x @ controller.K[t].T + open_loop[:, t]
        Z[:, t, :dX], Z[:, t, dX:] = x, u
        if t < T - 1:
            x = Z[:, t] @ dynamics.F[t].T + dynamics.f[t]
    return (0.5 * np.einsum("nti,tij,ntj->nt", Z, cost.C, Z) + np.einsum("nti,ti->nt", Z, cost.c)
            + cost.const[None])


def residual_share(step_costs: np.ndarray, residual: np.ndarray) -> float:
    """mean_i Σ_t |residual_it| / mean_i Σ_t |l_it|: how much of the sampled cost the model misses.

    Args:
        step_costs: l (N, T), the samples' costs.
        residual: (N, T), the samples' costs minus the model's prediction.
    """
    actual = float(np.abs(step_costs).sum(axis=1).mean())
    return float(np.abs(residual).sum(axis=1).mean()) / max(actual, 1e-300)
