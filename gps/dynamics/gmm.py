"""A Gaussian mixture as an explicit value: fitted with scikit-learn, evaluated with batched numpy.

Generic: it knows points (P, d), nothing about dynamics or policies.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.special import logsumexp
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture


@dataclass(frozen=True)
class GaussianMixtureModel:
    """A full-covariance Gaussian mixture p(x) = Σ_k w_k N(x; μ_k, Σ_k).

    Args:
        weights: w, (K,), non-negative, summing to one.
        means: μ, (K, d).
        covariances: Σ, (K, d, d), symmetric positive definite.
    """

    weights: np.ndarray
    means: np.ndarray
    covariances: np.ndarray

    def __post_init__(self) -> None:
        K, d = self.means.shape
        if self.weights.shape != (K,):
            raise ValueError(f"mixture weights have shape {self.weights.shape}, expected {(K,)}")
        if self.covariances.shape != (K, d, d):
            raise ValueError(f"mixture covariances have shape {self.covariances.shape}, expected {(K, d, d)}")

    @property
    def n_clusters(self) -> int:
        return self.means.shape[0]

    @property
    def dim(self) -> int:
        return self.means.shape[1]

    @cached_property
    def precision_cholesky(self) -> np.ndarray:
        """(K, d, d) upper-triangular P_k with P_k P_kᵀ = Σ_k⁻¹, so (x − μ_k) P_k is whitened."""
        lower = np.linalg.cholesky(self.covariances)
        identity = np.broadcast_to(np.eye(self.dim), lower.shape)
        return np.swapaxes(np.linalg.solve(lower, identity), 1, 2)

    def log_weighted_densities(self, points: np.ndarray) -> np.ndarray:
        """log(w_k N(x; μ_k, Σ_k)) for every point and cluster.

        Args:
            points: (P, d).

        Returns:
            (P, K).
        """
        points = np.asarray(points, dtype=np.float64)
        precision_cholesky = self.precision_cholesky
        K, d = self.means.shape
        # (P, K, d) whitened residuals of every point under every cluster, as one (P, d) @ (d, K d) product.
        whitened = (points @ np.swapaxes(precision_cholesky, 0, 1).reshape(d, K * d)).reshape(-1, K, d)
        whitened -= np.einsum("kd,kde->ke", self.means, precision_cholesky)[None, :, :]
        log_det_precision = np.log(np.diagonal(precision_cholesky, axis1=1, axis2=2)).sum(axis=1)  # (K,)
        log_density = (-0.5 * np.einsum("pkd,pkd->pk", whitened, whitened)
                       + log_det_precision[None, :] - 0.5 * self.dim * np.log(2.0 * np.pi))
        with np.errstate(divide="ignore"):
            return log_density + np.log(self.weights)[None, :]

    def responsibilities(self, points: np.ndarray) -> np.ndarray:
        """Posterior cluster probabilities p(k | x).

        Args:
            points: (P, d).

        Returns:
            (P, K), rows summing to one.
        """
        log_joint = self.log_weighted_densities(points)
        return np.exp(log_joint - logsumexp(log_joint, axis=1, keepdims=True))

    def mean_log_likelihood(self, points: np.ndarray) -> float:
        """Average log p(x) over points (P, d)."""
        return float(logsumexp(self.log_weighted_densities(points), axis=1).mean())

    def moment_match(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per time step, the moments of the mixture reweighted by that step's average responsibilities.

        With w_tk the responsibilities of step t's points averaged over the points:
        mean_t = Σ_k w_tk μ_k and cov_t = Σ_k w_tk (Σ_k + (μ_k − mean_t)(μ_k − mean_t)ᵀ)
        (Berkeley GPS ``GMM.inference``/``GMM.moments``).

        Args:
            points: (T, N, d).

        Returns:
            mean: (T, d).
            cov: (T, d, d), symmetric.
        """
        points = np.asarray(points, dtype=np.float64)
        T, N, d = points.shape
        cluster_weights = self.responsibilities(points.reshape(T * N, d)).reshape(T, N, -1).mean(axis=1)  # (T, K)
        mean = cluster_weights @ self.means
        offsets = self.means[None, :, :] - mean[:, None, :]  # (T, K, d)
        cov = ((cluster_weights @ self.covariances.reshape(self.n_clusters, d * d)).reshape(T, d, d)
               + np.swapaxes(offsets * cluster_weights[:, :, None], 1, 2) @ offsets)
        return mean, 0.5 * (cov + np.swapaxes(cov, 1, 2))

    def affine_transformed(self, scale: np.ndarray, shift: np.ndarray) -> "GaussianMixtureModel":
        """The mixture of x' = scale ⊙ x + shift (scale, shift: (d,)); used to carry a fit across re-normalisations."""
        return GaussianMixtureModel(weights=self.weights, means=self.means * scale + shift,
                                    covariances=self.covariances * scale[:, None] * scale[None, :])

    def to_arrays(self, prefix: str = "") -> dict[str, np.ndarray]:
        """A dict of plain arrays for np.savez (no pickle)."""
        return {f"{prefix}weights": self.weights, f"{prefix}means": self.means,
                f"{prefix}covariances": self.covariances}

    @classmethod
    def from_arrays(cls, arrays, prefix: str = "") -> "GaussianMixtureModel":
        return cls(weights=np.asarray(arrays[f"{prefix}weights"], dtype=np.float64),
                   means=np.asarray(arrays[f"{prefix}means"], dtype=np.float64),
                   covariances=np.asarray(arrays[f"{prefix}covariances"], dtype=np.float64))

    @classmethod
    def fit(cls, points: np.ndarray, n_clusters: int, seed: int, previous: "GaussianMixtureModel | None" = None,
            max_iterations: int = 100, tolerance: float = 1e-3, reg_covar: float = 1e-6
            ) -> "GaussianMixtureModel":
        """Fit by EM (scikit-learn, full covariances, one initialisation), deterministic given the seed.

        When ``previous`` has the same number of clusters and dimension, EM starts from its weights,
        means and precisions (a warm start: consecutive iterations refit in a few EM steps); otherwise
        from k-means.

        Args:
            points: (P, d), P ≥ n_clusters.
            n_clusters: K.
            seed: seeds k-means and scikit-learn's random state.
            previous: the last fit, already expressed in the coordinates of ``points``.
            max_iterations: EM iteration cap.
            tolerance: stop when the mean log-likelihood per point improves by less than this.
            reg_covar: added to every covariance diagonal.

        Returns:
            The fitted mixture (covariances include reg_covar).
        """
        points = np.asarray(points, dtype=np.float64)
        if points.ndim != 2:
            raise ValueError(f"points must have shape (P, d), got {points.shape}")
        if not 1 <= n_clusters <= points.shape[0]:
            raise ValueError(f"n_clusters must lie in [1, {points.shape[0]}] (the number of points), got {n_clusters}")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**32:
            raise ValueError(f"seed must be an integer in [0, 2**32), got {seed!r}")
        warm = previous is not None and previous.n_clusters == n_clusters and previous.dim == points.shape[1]
        if warm:
            previous = _reseed_dead_clusters(previous, points, seed, reg_covar)
            precision_cholesky = previous.precision_cholesky
            precisions = precision_cholesky @ np.swapaxes(precision_cholesky, 1, 2)
            estimator = _WarmStartedGaussianMixture(
                n_components=n_clusters, covariance_type="full", tol=tolerance, reg_covar=reg_covar,
                max_iter=max_iterations, n_init=1, random_state=seed,
                weights_init=previous.weights / previous.weights.sum(), means_init=previous.means,
                precisions_init=0.5 * (precisions + np.swapaxes(precisions, 1, 2)))
        else:
            estimator = GaussianMixture(n_components=n_clusters, covariance_type="full", tol=tolerance,
                                        reg_covar=reg_covar, max_iter=max_iterations, n_init=1,
                                        init_params="kmeans", random_state=seed)
        with warnings.catch_warnings():
            # Hitting the iteration cap is expected and harmless with warm starts.
            warnings.simplefilter("ignore", ConvergenceWarning)
            estimator.fit(points)
        return cls(weights=np.asarray(estimator.weights_, dtype=np.float64),
                   means=np.asarray(estimator.means_, dtype=np.float64),
                   covariances=np.asarray(estimator.covariances_, dtype=np.float64))


def _reseed_dead_clusters(mixture: GaussianMixtureModel, points: np.ndarray, seed: int, reg_covar: float
                          ) -> GaussianMixtureModel:
    """Restart clusters holding less than one point's weight (collapsed to reg_covar · I by EM): a dead cluster
    would otherwise persist through warm starts and, with its tiny covariance, grab the responsibility of any
    point near its mean. Each restarts at a random data point with the pooled covariance."""
    dead = mixture.weights * points.shape[0] < 1.0
    if not dead.any():
        return mixture
    rng = np.random.default_rng(seed)
    weights, means, covariances = mixture.weights.copy(), mixture.means.copy(), mixture.covariances.copy()
    means[dead] = points[rng.choice(points.shape[0], size=int(dead.sum()), replace=False)]
    covariances[dead] = np.cov(points, rowvar=False).reshape(mixture.dim, mixture.dim) + reg_covar * np.eye(mixture.dim)
    weights[dead] = 1.0 / mixture.n_clusters
    return GaussianMixtureModel(weights=weights / weights.sum(), means=means, covariances=covariances)


class _WarmStartedGaussianMixture(GaussianMixture):
    """GaussianMixture that, given all three *_init arrays, skips computing the unused initial
    responsibilities (scikit-learn otherwise runs its init_params step, a full M-step's cost, and discards it)."""

    def _initialize_parameters(self, X, random_state, xp=None):
        self._initialize(X, None)
