"""The GMM dynamics prior: a mixture over (x_t, u_t, x_{t+1}) tuples of recent trajectories, turned into a
per-time-step normal-inverse-Wishart prior for the dynamics regression.

Pseudo-counts follow the Berkeley GPS ``DynamicsPriorGMM.eval`` / ``GMM.inference``: with P the number of
tuples the mixture was fitted on and D = 2 dX + dU,

    m = strength,   n0 = strength · max(P − D − 2, 0) / P   (≈ strength for P ≫ D),
    Φ = m · Σ_mix,

where Σ_mix is the responsibility-weighted mixture covariance of the step's tuples. So the prior acts as
about ``strength`` pseudo-observations whose covariance is Σ_mix: with N samples the MAP covariance is
≈ (N S + strength Σ_mix) / (N + strength), which fills the directions the few samples do not span.
(Berkeley's n0 is the inverse-Wishart degrees of freedom of P points, P − D − 2, normalised by P; we clip
it at zero so that a small buffer cannot make N + n0 non-positive.)
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from gps.dynamics.gmm import GaussianMixtureModel
from gps.dynamics.mixture_prior import NormalisedMixture, fit_normalised_mixture, mixture_niw_prior
from gps.dynamics.niw import NormalInverseWishart


@dataclass(frozen=True)
class DynamicsPriorConfig:
    """Settings of the GMM dynamics prior.

    Args:
        max_trajectories: trajectories kept in the buffer (the most recent).
        max_clusters: upper bound on the number of mixture clusters.
        min_points_per_cluster: K = clip(floor(tuples / this), 1, max_clusters).
        strength: pseudo-observation count of the prior (m ≈ n0 ≈ strength).
        regularization: added to the (x, u) block of the joint covariance in the dynamics fit.
        std_floor: lower bound on the per-dimension std used to normalise tuples (data units).
        mixture_max_iterations: EM iteration cap for a cold fit (k-means initialisation).
        mixture_warm_max_iterations: EM iteration cap for a refit warm-started from the previous mixture;
            a few steps suffice because consecutive buffers come from similar trajectories, and each
            scikit-learn EM step costs ~50 ms at T=100, D=71, K=20 (see benchmarks/bench_dynamics.py).
        mixture_tolerance: EM stops when the mean log-likelihood per tuple improves by less.
        mixture_reg_covar: added to each cluster covariance's diagonal (normalised units).
    """

    max_trajectories: int = 20
    max_clusters: int = 20
    min_points_per_cluster: int = 40
    strength: float = 1.0
    regularization: float = 1e-6
    std_floor: float = 1e-6
    mixture_max_iterations: int = 100
    mixture_warm_max_iterations: int = 5
    mixture_tolerance: float = 1e-3
    mixture_reg_covar: float = 1e-6

    def __post_init__(self) -> None:
        for name in ("max_trajectories", "max_clusters", "min_points_per_cluster", "mixture_max_iterations",
                     "mixture_warm_max_iterations"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"DynamicsPriorConfig.{name} must be an integer ≥ 1, got {value!r}")
        for name, allow_zero in (("strength", False), ("regularization", True), ("std_floor", False),
                                 ("mixture_tolerance", False), ("mixture_reg_covar", True)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
                raise ValueError(f"DynamicsPriorConfig.{name} must be a number, got {value!r}")
            if not np.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
                bound = "≥ 0" if allow_zero else "> 0"
                raise ValueError(f"DynamicsPriorConfig.{name} must be finite and {bound}, got {value!r}")


def transition_tuples(X: np.ndarray, U: np.ndarray) -> np.ndarray:
    """The joint vectors [x_t; u_t; x_{t+1}] of every transition.

    Args:
        X: (N, T, dX).
        U: (N, T, dU).

    Returns:
        (T-1, N, 2 dX + dU), time-major.
    """
    tuples = np.concatenate([X[:, :-1], U[:, :-1], X[:, 1:]], axis=2)
    return np.ascontiguousarray(np.swapaxes(tuples, 0, 1))


def check_trajectories(X: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Validate a batch of trajectories X (N, T, dX), U (N, T, dU); return them as float64."""
    X = np.asarray(X, dtype=np.float64)
    U = np.asarray(U, dtype=np.float64)
    if X.ndim != 3 or U.ndim != 3 or X.shape[:2] != U.shape[:2]:
        raise ValueError(f"X and U must have shapes (N, T, dX) and (N, T, dU), got {X.shape} and {U.shape}")
    if X.shape[0] < 1 or X.shape[1] < 2:
        raise ValueError(f"need at least one trajectory of at least two steps, got X of shape {X.shape}")
    if not np.isfinite(X).all():
        raise ValueError("X contains NaN or infinite values")
    if not np.isfinite(U).all():
        raise ValueError("U contains NaN or infinite values")
    return X, U


@dataclass(frozen=True)
class DynamicsPrior:
    """A value: the trajectory buffer, the mixture fitted on its normalised tuples, the normalisation.

    ``DynamicsPrior(config)`` is the empty prior; ``update`` returns a new value. Hold one per condition
    (or share one); nothing is mutated.

    Args:
        config: settings.
        X: buffered states, (B, T, dX), most recent last; None when empty.
        U: buffered actions, (B, T, dU); None when empty.
        mixture: fitted on normalised tuples (D = 2 dX + dU); None when empty.
        tuple_mean: normalisation offset, (D,).
        tuple_std: normalisation scale (floored), (D,).
    """

    config: DynamicsPriorConfig
    X: np.ndarray | None = None
    U: np.ndarray | None = None
    mixture: GaussianMixtureModel | None = None
    tuple_mean: np.ndarray | None = None
    tuple_std: np.ndarray | None = None

    @property
    def is_fitted(self) -> bool:
        return self.mixture is not None

    @property
    def n_points(self) -> int:
        """P, the number of tuples the mixture was fitted on."""
        return 0 if self.X is None else self.X.shape[0] * (self.X.shape[1] - 1)

    def update(self, X: np.ndarray, U: np.ndarray, seed: int) -> "DynamicsPrior":
        """Append trajectories, drop the oldest beyond max_trajectories, refit the mixture.

        The mixture is warm-started from the previous fit (re-expressed in the new normalisation) when
        the number of clusters is unchanged.

        Args:
            X: new states, (N, T, dX).
            U: new actions, (N, T, dU).
            seed: seeds the mixture fit.

        Returns:
            The updated prior.
        """
        X, U = check_trajectories(X, U)
        if self.X is not None:
            if X.shape[1:] != self.X.shape[1:] or U.shape[1:] != self.U.shape[1:]:
                raise ValueError(f"new trajectories have shapes {X.shape[1:]}, {U.shape[1:]}; the buffer holds "
                                 f"{self.X.shape[1:]}, {self.U.shape[1:]}")
            X = np.concatenate([self.X, X], axis=0)
            U = np.concatenate([self.U, U], axis=0)
        X = X[-self.config.max_trajectories:]
        U = U[-self.config.max_trajectories:]
        tuples = transition_tuples(X, U).reshape(-1, 2 * X.shape[2] + U.shape[2])
        previous = None
        if self.mixture is not None:
            previous = NormalisedMixture(self.mixture, self.tuple_mean, self.tuple_std, self.n_points)
        config = self.config
        fitted = fit_normalised_mixture(
            tuples, seed, previous, max_clusters=config.max_clusters,
            min_points_per_cluster=config.min_points_per_cluster, std_floor=config.std_floor,
            max_iterations=config.mixture_max_iterations, warm_max_iterations=config.mixture_warm_max_iterations,
            tolerance=config.mixture_tolerance, reg_covar=config.mixture_reg_covar)
        return DynamicsPrior(config=self.config, X=X, U=U, mixture=fitted.mixture, tuple_mean=fitted.mean,
                             tuple_std=fitted.std)

    def evaluate(self, X: np.ndarray, U: np.ndarray) -> NormalInverseWishart:
        """The NIW prior for each of the T-1 transitions of the given (current) samples.

        Args:
            X: (N, T, dX).
            U: (N, T, dU).

        Returns:
            (μ0 (T-1, D), Φ (T-1, D, D), m (T-1,), n0 (T-1,)) in data units, D = 2 dX + dU.
        """
        if self.mixture is None:
            raise ValueError("the dynamics prior is empty; call update() before evaluate()")
        X, U = check_trajectories(X, U)
        if X.shape[2] != self.X.shape[2] or U.shape[2] != self.U.shape[2]:
            raise ValueError(f"samples have dX={X.shape[2]}, dU={U.shape[2]}; the prior was fitted with "
                             f"dX={self.X.shape[2]}, dU={self.U.shape[2]}")
        fitted = NormalisedMixture(self.mixture, self.tuple_mean, self.tuple_std, self.n_points)
        return mixture_niw_prior(fitted, transition_tuples(X, U), self.config.strength)

    def to_arrays(self, prefix: str = "") -> dict[str, np.ndarray]:
        """A dict of plain arrays (config included) for np.savez(allow_pickle=False)."""
        arrays = {f"{prefix}config_{field.name}": np.asarray(getattr(self.config, field.name))
                  for field in fields(DynamicsPriorConfig)}
        arrays[f"{prefix}is_fitted"] = np.asarray(self.is_fitted)
        if self.is_fitted:
            arrays.update({f"{prefix}X": self.X, f"{prefix}U": self.U, f"{prefix}tuple_mean": self.tuple_mean,
                           f"{prefix}tuple_std": self.tuple_std})
            arrays.update(self.mixture.to_arrays(prefix=f"{prefix}mixture_"))
        return arrays

    @classmethod
    def from_arrays(cls, arrays, prefix: str = "") -> "DynamicsPrior":
        config = DynamicsPriorConfig(**{field.name: np.asarray(arrays[f"{prefix}config_{field.name}"]).item()
                                        for field in fields(DynamicsPriorConfig)})
        if not bool(np.asarray(arrays[f"{prefix}is_fitted"])):
            return cls(config=config)
        return cls(config=config, X=np.asarray(arrays[f"{prefix}X"], dtype=np.float64),
                   U=np.asarray(arrays[f"{prefix}U"], dtype=np.float64),
                   mixture=GaussianMixtureModel.from_arrays(arrays, prefix=f"{prefix}mixture_"),
                   tuple_mean=np.asarray(arrays[f"{prefix}tuple_mean"], dtype=np.float64),
                   tuple_std=np.asarray(arrays[f"{prefix}tuple_std"], dtype=np.float64))
