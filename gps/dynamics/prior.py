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

Two reductions are configurable, to measure what the mixture is worth: ``max_clusters = 1`` makes the
prior a single Gaussian over all buffered tuples (a global linear model), and ``prior = "none"`` drops
it, leaving plain per-step maximum-likelihood regression on the current samples (with N ≤ dX + dU
samples it is held up by the ridge alone).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import ClassVar

import numpy as np

from gps.checks import one_of, positive, require
from gps.dynamics.gmm import GaussianMixtureModel
from gps.dynamics.mixture_prior import (MixturePriorConfig, NormalisedMixture, fit_normalised_mixture,
                                        mixture_niw_prior)
from gps.dynamics.niw import NormalInverseWishart


@dataclass(frozen=True)
class DynamicsPriorConfig(MixturePriorConfig):
    """Settings of the GMM dynamics prior: the shared mixture-prior settings (see
    :class:`MixturePriorConfig`; ``regularization`` acts on the (x, u) block) plus the buffer.

    Args:
        prior: ``"gmm"``, the mixture prior; ``"none"``, plain per-step regression on the current
            samples (no buffer, no mixture: ``update`` keeps the prior empty, ``evaluate`` gives None);
            ``"physics"``, the agent's linearised dynamics around the samples' mean as the prior
            (``gps.dynamics.physics_prior``; no buffer, no mixture, as ``"none"`` here); ``"gmm+physics"``,
            both priors pooled as two sets of pseudo-observations. The physics ones need an agent that
            is ``gps.task.LinearisesDynamics``.
        physics_strength: pseudo-observation count of the physics prior (m = n0 = this).
        max_trajectories: trajectories kept in the buffer (the most recent).
        max_model_spread: a fitted model is refitted with a ten times stronger ridge while it predicts
            more than this multiple of the state spread its own samples show under the controller
            that produced them (:func:`gps.traj_opt.model_check.model_spread_ratio`).
        max_regularization: the strongest ridge that fallback tries; if the model still fails the
            check there, the best-explaining fit is used and a warning is logged.
        check_under_reference: also hold each model to ``max_model_spread`` under the C-step's
            reference where it is not the sampling controller (MDGPS's linearised policy). Off by
            default: it removes η blow-ups on the reach and changes how other tasks train, which
            was measured for some of them only (docs/mdgps.md).
    """

    prior: str = "gmm"
    physics_strength: float = 1.0
    max_trajectories: int = 20
    max_model_spread: float = 5.0
    max_regularization: float = 1e-2
    check_under_reference: bool = False

    PRIORS: ClassVar[tuple[str, ...]] = ("gmm", "none", "physics", "gmm+physics")

    @property
    def uses_mixture(self) -> bool:
        """Whether the prior holds a buffer and a mixture (``"gmm"``, ``"gmm+physics"``)."""
        return self.prior in ("gmm", "gmm+physics")

    @property
    def uses_physics(self) -> bool:
        """Whether the fit needs the agent's linearised dynamics (``"physics"``, ``"gmm+physics"``)."""
        return self.prior in ("physics", "gmm+physics")

    def __post_init__(self) -> None:
        super().__post_init__()
        one_of("DynamicsPriorConfig.prior", self.prior, self.PRIORS)
        for name in ("max_trajectories", "physics_strength", "max_regularization"):
            positive(f"DynamicsPriorConfig.{name}", getattr(self, name))
        require(self.max_model_spread > 1.0,
                f"DynamicsPriorConfig.max_model_spread must be > 1, got {self.max_model_spread!r}")
        require(self.max_regularization >= self.regularization,
                f"DynamicsPriorConfig.max_regularization ({self.max_regularization!r}) is below "
                f"regularization ({self.regularization!r})")

    def ridge_schedule(self) -> tuple[float, ...]:
        """The ridge strengths the fitter tries in turn: regularization, ×10, … up to max_regularization."""
        levels = [self.regularization]
        base = max(self.regularization, 1e-12)
        for power in range(1, 40):
            if levels[-1] >= self.max_regularization:
                break
            levels.append(min(float(f"{base * 10.0 ** power:.12g}"), self.max_regularization))
        return tuple(levels)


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
            The updated prior (``self``, still empty, when ``config.prior`` is ``"none"`` or ``"physics"``).
        """
        X, U = check_trajectories(X, U)
        if not self.config.uses_mixture:
            return self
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
        fitted = fit_normalised_mixture(tuples, seed, previous, self.config)
        return DynamicsPrior(config=self.config, X=X, U=U, mixture=fitted.mixture, tuple_mean=fitted.mean,
                             tuple_std=fitted.std)

    def evaluate(self, X: np.ndarray, U: np.ndarray) -> NormalInverseWishart | None:
        """The NIW prior for each of the T-1 transitions of the given (current) samples.

        Args:
            X: (N, T, dX).
            U: (N, T, dU).

        Returns:
            (μ0 (T-1, D), Φ (T-1, D, D), m (T-1,), n0 (T-1,)) in data units, D = 2 dX + dU; None when
            ``config.prior`` is ``"none"`` or ``"physics"`` (no mixture).
        """
        if not self.config.uses_mixture:
            return None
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
        # A field left None (max_points) is not written: read back, it takes its default, None.
        arrays = {f"{prefix}config_{field.name}": np.asarray(getattr(self.config, field.name))
                  for field in fields(DynamicsPriorConfig) if getattr(self.config, field.name) is not None}
        arrays[f"{prefix}is_fitted"] = np.asarray(self.is_fitted)
        if self.is_fitted:
            arrays.update({f"{prefix}X": self.X, f"{prefix}U": self.U, f"{prefix}tuple_mean": self.tuple_mean,
                           f"{prefix}tuple_std": self.tuple_std})
            arrays.update(self.mixture.to_arrays(prefix=f"{prefix}mixture_"))
        return arrays

    @classmethod
    def from_arrays(cls, arrays, prefix: str = "") -> "DynamicsPrior":
        # Fields added after a checkpoint was written take their defaults.
        config = DynamicsPriorConfig(**{field.name: np.asarray(arrays[f"{prefix}config_{field.name}"]).item()
                                        for field in fields(DynamicsPriorConfig)
                                        if f"{prefix}config_{field.name}" in arrays})
        if not bool(np.asarray(arrays[f"{prefix}is_fitted"])):
            return cls(config=config)
        return cls(config=config, X=np.asarray(arrays[f"{prefix}X"], dtype=np.float64),
                   U=np.asarray(arrays[f"{prefix}U"], dtype=np.float64),
                   mixture=GaussianMixtureModel.from_arrays(arrays, prefix=f"{prefix}mixture_"),
                   tuple_mean=np.asarray(arrays[f"{prefix}tuple_mean"], dtype=np.float64),
                   tuple_std=np.asarray(arrays[f"{prefix}tuple_std"], dtype=np.float64))
