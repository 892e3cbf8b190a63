"""The generic GMM → normal-inverse-Wishart prior shared by the dynamics and the policy linearisation.

A Gaussian mixture is fitted on normalised joint vectors [inputs; outputs]; at each time step the
responsibilities of that step's points moment-match the mixture into a Gaussian, which becomes the
NIW prior (μ0, Φ, m, n0) of the per-step linear-Gaussian regression (``gps.dynamics.niw``).

Pseudo-counts follow the Berkeley GPS ``GMM.inference``: with P the number of points the mixture was
fitted on and D their dimension, m = strength, n0 = strength · max(P − D − 2, 0) / P, Φ = m · Σ_mix.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gps.dynamics.gmm import GaussianMixtureModel
from gps.dynamics.niw import NormalInverseWishart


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


def fit_normalised_mixture(points: np.ndarray, seed: int, previous: NormalisedMixture | None, *, max_clusters: int,
                           min_points_per_cluster: int, std_floor: float, max_iterations: int,
                           warm_max_iterations: int, tolerance: float, reg_covar: float) -> NormalisedMixture:
    """Fit a mixture to ``points`` (P, D) normalised per dimension, warm-started from ``previous``.

    K = clip(P // min_points_per_cluster, 1, max_clusters). When ``previous`` has the same K, its
    clusters are re-expressed in the new normalisation and EM continues from them for at most
    ``warm_max_iterations``; otherwise EM starts from k-means.
    """
    mean = points.mean(axis=0)
    std = np.maximum(points.std(axis=0), std_floor)
    n_clusters = int(np.clip(points.shape[0] // min_points_per_cluster, 1, max_clusters))
    warm = None
    if previous is not None and previous.mixture.n_clusters == n_clusters and previous.mean.shape == mean.shape:
        # Old normalised z = (y − a)/s ⇒ new z' = (y − a')/s' = z · s/s' + (a − a')/s'.
        warm = previous.mixture.affine_transformed(previous.std / std, (previous.mean - mean) / std)
    mixture = GaussianMixtureModel.fit((points - mean) / std, n_clusters, seed, previous=warm,
                                       max_iterations=max_iterations if warm is None else warm_max_iterations,
                                       tolerance=tolerance, reg_covar=reg_covar)
    return NormalisedMixture(mixture=mixture, mean=mean, std=std, n_points=int(points.shape[0]))


def mixture_niw_prior(fitted: NormalisedMixture, points: np.ndarray, strength: float) -> NormalInverseWishart:
    """The per-step NIW prior for ``points`` (S, N, D) (S time steps of N points), in data units."""
    steps, _, dim = points.shape
    mean_normalised, cov_normalised = fitted.mixture.moment_match((points - fitted.mean) / fitted.std)
    mean = mean_normalised * fitted.std + fitted.mean
    cov = cov_normalised * fitted.std[:, None] * fitted.std[None, :]
    scatter_count = strength * max(fitted.n_points - dim - 2, 0) / fitted.n_points
    return NormalInverseWishart(mean=mean, scatter=strength * cov, mean_count=np.full(steps, float(strength)),
                                scatter_count=np.full(steps, scatter_count))
