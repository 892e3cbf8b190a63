"""Fit time-varying linear-Gaussian dynamics to sampled trajectories, per time step, with an optional GMM prior."""

from __future__ import annotations

import numpy as np

from gps.dynamics.linear_gaussian import LinearGaussianDynamics
from gps.dynamics.niw import fit_linear_gaussian
from gps.dynamics.prior import DynamicsPrior, check_trajectories, transition_tuples


def fit_dynamics(X: np.ndarray, U: np.ndarray, prior: DynamicsPrior | None, regularization: float = 1e-6,
                 initial_state_var: float = 1e-6) -> LinearGaussianDynamics:
    """Regress x_{t+1} on (x_t, u_t) over the samples at every step, with the NIW MAP posterior.

    All T-1 steps are solved at once (batched); entry T-1 of F, f, cov is zero.

    Args:
        X: states, (N, T, dX).
        U: actions, (N, T, dU).
        prior: a fitted DynamicsPrior (evaluated on these samples), or None for plain regression
            (which needs N > dX + dU to be well posed).
        regularization: added to the (x, u) block of each step's joint covariance.
        initial_state_var: diagonal floor added to the initial-state sample covariance.

    Returns:
        LinearGaussianDynamics with F (T, dX, dX+dU), f (T, dX), cov (T, dX, dX), x0_mean (dX,),
        x0_cov (dX, dX) (sample covariance of X[:, 0] + initial_state_var · I).
    """
    X, U = check_trajectories(X, U)
    N, T, dX = X.shape
    dU = U.shape[2]
    niw_prior = None if prior is None else prior.evaluate(X, U)
    conditional = fit_linear_gaussian(transition_tuples(X, U), dX + dU, niw_prior, regularization)
    F = np.zeros((T, dX, dX + dU))
    f = np.zeros((T, dX))
    cov = np.zeros((T, dX, dX))
    F[:-1], f[:-1], cov[:-1] = conditional.gain, conditional.offset, conditional.cov
    x0 = X[:, 0]
    x0_mean = x0.mean(axis=0)
    x0_cov = np.cov(x0, rowvar=False).reshape(dX, dX) if N > 1 else np.zeros((dX, dX))
    x0_cov = 0.5 * (x0_cov + x0_cov.T) + initial_state_var * np.eye(dX)
    return LinearGaussianDynamics(F=F, f=f, cov=cov, x0_mean=x0_mean, x0_cov=x0_cov)
