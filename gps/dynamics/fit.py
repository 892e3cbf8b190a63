"""Fit time-varying linear-Gaussian dynamics to sampled trajectories, per time step, with an optional GMM
prior, physics prior (``gps.dynamics.physics_prior``) or both."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gps.dynamics.linear_gaussian import LinearGaussianDynamics
from gps.dynamics.niw import NormalInverseWishart, condition_on_inputs, map_joint_gaussian
from gps.dynamics.physics_prior import PhysicsLinearisation, check_linearisation, physics_niw_prior, pooled_niw
from gps.dynamics.prior import DynamicsPrior, check_trajectories, transition_tuples


_STEPS_PER_CHUNK = 16


@dataclass(frozen=True)
class JointFit:
    """The MAP joint Gaussians of (x_t, u_t, x_{t+1}) at every step, before conditioning.

    Conditioning is cheap next to the prior's evaluation, so a fit can be conditioned at several
    ridge strengths (:meth:`dynamics`) when the first one gives an unusable model.

    Args:
        mean: (T-1, 2 dX + dU).
        cov: (T-1, 2 dX + dU, 2 dX + dU).
        dX, dU: state and action dimensions.
        x0_mean: (dX,), the mean of the samples' first states.
        x0_cov: (dX, dX), their sample covariance plus the initial-state variance floor.
    """

    mean: np.ndarray
    cov: np.ndarray
    dX: int
    dU: int
    x0_mean: np.ndarray
    x0_cov: np.ndarray

    def dynamics(self, regularization: float) -> LinearGaussianDynamics:
        """The conditional x_{t+1} | (x_t, u_t), with ``regularization`` added to the (x, u) block's diagonal.

        Returns:
            LinearGaussianDynamics with F (T, dX, dX+dU), f (T, dX), cov (T, dX, dX); entry T-1 is zero.
        """
        conditional = condition_on_inputs(self.mean, self.cov, self.dX + self.dU, regularization)
        T = self.mean.shape[0] + 1
        F = np.zeros((T, self.dX, self.dX + self.dU))
        f = np.zeros((T, self.dX))
        cov = np.zeros((T, self.dX, self.dX))
        F[:-1], f[:-1], cov[:-1] = conditional.gain, conditional.offset, conditional.cov
        return LinearGaussianDynamics(F=F, f=f, cov=cov, x0_mean=self.x0_mean, x0_cov=self.x0_cov)


def fit_joint(X: np.ndarray, U: np.ndarray, prior: DynamicsPrior | None, initial_state_var: float = 1e-6,
              physics: PhysicsLinearisation | None = None) -> JointFit:
    """The NIW MAP joint Gaussian of each step's transitions (see :func:`fit_dynamics`)."""
    X, U = check_trajectories(X, U)
    N, T, dX = X.shape
    tuples = transition_tuples(X, U)
    config = getattr(prior, "config", None)  # None: any object with evaluate(X, U), evaluated as it is
    mixture = prior is not None and (config is None or config.uses_mixture)
    physical = config is not None and config.uses_physics
    if physical and physics is None:
        raise ValueError(f"the dynamics prior {prior.config.prior!r} needs the agent's linearised dynamics")
    if not mixture and not physical:
        mean, cov = map_joint_gaussian(tuples, None)
    else:
        physics_prior = None
        if physical:  # over all steps at once: its covariances pool the steps
            model = check_linearisation(physics.F, physics.f, T, dX, U.shape[2])
            physics_prior = physics_niw_prior(model, tuples, prior.config.physics_strength)
        # Every step is independent: a few at a time, so that their (steps, D, D) arrays stay in cache
        # through the prior's evaluation and the MAP estimate (each a handful of passes over them). A
        # prior of another kind is evaluated on all steps at once, as it may not take a part of them.
        chunk = _STEPS_PER_CHUNK if isinstance(prior, DynamicsPrior) else T - 1
        mean = np.empty(tuples.shape[::2])
        cov = np.empty(tuples.shape[:1] + tuples.shape[2:] * 2)
        for start in range(0, T - 1, chunk):
            stop = min(start + chunk, T - 1)
            niw_prior = prior.evaluate(X[:, start:stop + 1], U[:, start:stop + 1]) if mixture else None
            if physics_prior is not None:
                part = NormalInverseWishart(*(array[start:stop] for array in physics_prior))
                niw_prior = part if niw_prior is None else pooled_niw(niw_prior, part)
            mean[start:stop], cov[start:stop] = map_joint_gaussian(tuples[start:stop], niw_prior)
    x0 = X[:, 0]
    x0_cov = np.cov(x0, rowvar=False).reshape(dX, dX) if N > 1 else np.zeros((dX, dX))
    x0_cov = 0.5 * (x0_cov + x0_cov.T) + initial_state_var * np.eye(dX)
    return JointFit(mean=mean, cov=cov, dX=dX, dU=U.shape[2], x0_mean=x0.mean(axis=0), x0_cov=x0_cov)


def fit_dynamics(X: np.ndarray, U: np.ndarray, prior: DynamicsPrior | None, regularization: float = 1e-6,
                 initial_state_var: float = 1e-6, physics: PhysicsLinearisation | None = None
                 ) -> LinearGaussianDynamics:
    """Regress x_{t+1} on (x_t, u_t) over the samples at every step, with the NIW MAP posterior.

    All T-1 steps are solved at once (batched); entry T-1 of F, f, cov is zero.

    Args:
        X: states, (N, T, dX).
        U: actions, (N, T, dU).
        prior: a fitted DynamicsPrior (evaluated on these samples), or None (or a prior configured
            with ``prior="none"``) for plain regression, which needs N > dX + dU to be well posed.
            With ``prior="physics"`` or ``"gmm+physics"`` the physics prior is built from ``physics``.
        regularization: added to the (x, u) block of each step's joint covariance.
        initial_state_var: diagonal floor added to the initial-state sample covariance.
        physics: the agent's linearisation around these samples' mean (F (T, dX, dX+dU), f (T, dX)),
            needed by the physics priors, ignored by the others.

    Returns:
        LinearGaussianDynamics with F (T, dX, dX+dU), f (T, dX), cov (T, dX, dX), x0_mean (dX,),
        x0_cov (dX, dX) (sample covariance of X[:, 0] + initial_state_var · I).
    """
    return fit_joint(X, U, prior, initial_state_var, physics).dynamics(regularization)
