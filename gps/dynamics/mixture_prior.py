"""The generic GMM → normal-inverse-Wishart prior shared by the dynamics and the policy linearisation.

A Gaussian mixture is fitted on normalised joint vectors [inputs; outputs]; at each time step the
responsibilities of that step's points moment-match the mixture into a Gaussian, which becomes the
NIW prior (μ0, Φ, m, n0) of the per-step linear-Gaussian regression (``gps.dynamics.niw``).

Pseudo-counts follow the Berkeley GPS ``GMM.inference``: with P the number of points the mixture was
fitted on and D their dimension, m = strength, n0 = strength · max(P − D − 2, 0) / P, Φ = m · Σ_mix.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from gps.checks import non_negative, positive
from gps.config import Config
from gps.dynamics.gmm import GaussianMixtureModel
from gps.dynamics.niw import NormalInverseWishart


@dataclass(frozen=True)
class MixturePriorConfig(Config):
    """Settings of a GMM → NIW prior (shared by the dynamics prior and the policy linearisation).

    Args:
        max_clusters: upper bound on the number of mixture clusters.
        min_points_per_cluster: K = clip(floor(points / this), 1, max_clusters).
        strength: pseudo-observation count of the prior (m ≈ n0 ≈ strength).
        regularization: added to the input block of each step's joint covariance before conditioning.
        std_floor: lower bound on the per-dimension std used to normalise points (data units).
        mixture_max_iterations: EM iteration cap for a cold fit (k-means initialisation).
        mixture_warm_max_iterations: EM iteration cap for a refit warm-started from the previous mixture;
            a few steps suffice because consecutive fits see similar points, and each scikit-learn EM
            step costs ~50 ms at T=100, D=71, K=20 (see benchmarks/bench_dynamics.py).
        mixture_tolerance: EM stops when the mean log-likelihood per point improves by less.
        mixture_reg_covar: added to each cluster covariance's diagonal (normalised units).
        max_points: fit the mixture (normalisation, K and EM) on at most this many points, drawn
            without replacement from the fit's seed; None: on all. An EM step costs time in
            proportion to the points, and pooling many conditions' samples (the policy prior of a
            100-condition task: 50,000 points) gives far more than ``max_clusters`` clusters need.
            The NIW prior is still evaluated on every step's points.
    """

    max_clusters: int = 20
    min_points_per_cluster: int = 40
    strength: float = 1.0
    regularization: float = 1e-6
    std_floor: float = 1e-6
    mixture_max_iterations: int = 100
    mixture_warm_max_iterations: int = 5
    mixture_tolerance: float = 1e-3
    mixture_reg_covar: float = 1e-6
    max_points: int | None = None

    #: integer fields that must be ≥ 1
    _COUNTS: ClassVar[tuple[str, ...]] = ("max_clusters", "min_points_per_cluster", "mixture_max_iterations",
                                          "mixture_warm_max_iterations", "max_points")
    #: real fields that must be > 0, and those that may be 0
    _POSITIVE: ClassVar[tuple[str, ...]] = ("strength", "std_floor", "mixture_tolerance")
    _NON_NEGATIVE: ClassVar[tuple[str, ...]] = ("regularization", "mixture_reg_covar")

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in self._COUNTS + self._POSITIVE:
            positive(f"{type(self).__name__}.{name}", getattr(self, name))
        for name in self._NON_NEGATIVE:
            non_negative(f"{type(self).__name__}.{name}", getattr(self, name))


@dataclass(frozen=True)
class NormalisedMixture:
    """A mixture fitted on (points − mean) / std, with that normalisation and the point count.

    Args:
        mixture: fitted in normalised coordinates, dimension D.
        mean: normalisation offset, (D,).
        std: normalisation scale (floored), (D,).
        n_points: P, the number of points it was fitted on.
    """

    mixture: GaussianMixtureModel
    mean: np.ndarray
    std: np.ndarray
    n_points: int

    def to_arrays(self, prefix: str = "") -> dict[str, np.ndarray]:
        arrays = {f"{prefix}mean": self.mean, f"{prefix}std": self.std, f"{prefix}n_points": np.asarray(self.n_points)}
        arrays.update(self.mixture.to_arrays(prefix=f"{prefix}mixture_"))
        return arrays

    @classmethod
    def from_arrays(cls, arrays, prefix: str = "") -> "NormalisedMixture":
        return cls(mixture=GaussianMixtureModel.from_arrays(arrays, prefix=f"{prefix}mixture_"),
                   mean=np.asarray(arrays[f"{prefix}mean"], dtype=np.float64),
                   std=np.asarray(arrays[f"{prefix}std"], dtype=np.float64),
                   n_points=int(np.asarray(arrays[f"{prefix}n_points"])))


def fit_normalised_mixture(points: np.ndarray, seed: int, previous: NormalisedMixture | None,
                           config: MixturePriorConfig) -> NormalisedMixture:
    """Fit a mixture to ``points`` (P, D) normalised per dimension, warm-started from ``previous``.

    K = clip(P // min_points_per_cluster, 1, max_clusters). When ``previous`` has the same K, its
    clusters are re-expressed in the new normalisation and EM continues from them for at most
    ``mixture_warm_max_iterations``; otherwise EM starts from k-means. With ``config.max_points``
    below P, all of this is done on that many points drawn without replacement (from ``seed``; kept
    in their order), and P is their number.
    """
    if config.max_points is not None and points.shape[0] > config.max_points:
        rng = np.random.default_rng([seed, points.shape[0]])
        points = points[np.sort(rng.choice(points.shape[0], size=config.max_points, replace=False))]
    mean = points.mean(axis=0)
    std = np.maximum(points.std(axis=0), config.std_floor)
    n_clusters = int(np.clip(points.shape[0] // config.min_points_per_cluster, 1, config.max_clusters))
    warm = None
    if previous is not None and previous.mixture.n_clusters == n_clusters and previous.mean.shape == mean.shape:
        # Old normalised z = (y − a)/s ⇒ new z' = (y − a')/s' = z · s/s' + (a − a')/s'.
        warm = previous.mixture.affine_transformed(previous.std / std, (previous.mean - mean) / std)
    max_iterations = config.mixture_max_iterations if warm is None else config.mixture_warm_max_iterations
    mixture = GaussianMixtureModel.fit((points - mean) / std, n_clusters, seed, previous=warm,
                                       max_iterations=max_iterations, tolerance=config.mixture_tolerance,
                                       reg_covar=config.mixture_reg_covar)
    return NormalisedMixture(mixture=mixture, mean=mean, std=std, n_points=int(points.shape[0]))


def mixture_niw_prior(fitted: NormalisedMixture, points: np.ndarray, strength: float) -> NormalInverseWishart:
    """The per-step NIW prior for ``points`` (S, N, D) (S time steps of N points), in data units."""
    steps, _, dim = points.shape
    mean_normalised, cov_normalised = fitted.mixture.moment_match((points - fitted.mean) / fitted.std)
    mean = mean_normalised * fitted.std + fitted.mean
    scatter = cov_normalised  # becomes strength · cov in data units, in place (a (S, D, D) array)
    scatter *= fitted.std[:, None]
    scatter *= fitted.std[None, :]
    scatter *= strength
    scatter_count = strength * max(fitted.n_points - dim - 2, 0) / fitted.n_points
    return NormalInverseWishart(mean=mean, scatter=scatter, mean_count=np.full(steps, float(strength)),
                                scatter_count=np.full(steps, scatter_count))
