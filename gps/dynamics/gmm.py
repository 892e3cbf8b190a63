"""A Gaussian mixture as an explicit value: fitted with scikit-learn, evaluated with batched numpy.

Generic: it knows points (P, d), nothing about dynamics or policies.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.linalg.lapack import dtrtri
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture

from gps.checks import shapes
from gps.shapes import axis_size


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
        shapes("mixture", {"weights": (self.weights, (K,)), "covariances": (self.covariances, (K, d, d))})

    n_clusters = axis_size("means", 0)
    dim = axis_size("means", 1)

    @cached_property
    def precision_cholesky(self) -> np.ndarray:
        """(K, d, d) upper-triangular P_k with P_k P_kᵀ = Σ_k⁻¹, so (x − μ_k) P_k is whitened."""
        return _precision_cholesky(self.covariances)

    def log_weighted_densities(self, points: np.ndarray) -> np.ndarray:
        """log(w_k N(x; μ_k, Σ_k)) for every point and cluster.

        Args:
            points: (P, d).

        Returns:
            (P, K).
        """
        return _log_weighted_densities(np.asarray(points, dtype=np.float64), self.weights, self.means,
                                       self.precision_cholesky)

    def responsibilities(self, points: np.ndarray) -> np.ndarray:
        """Posterior cluster probabilities p(k | x).

        Args:
            points: (P, d).

        Returns:
            (P, K), rows summing to one.
        """
        log_joint = self.log_weighted_densities(points)
        return np.exp(log_joint - _log_sum_exp(log_joint)[:, None])

    def mean_log_likelihood(self, points: np.ndarray) -> float:
        """Average log p(x) over points (P, d)."""
        return float(_log_sum_exp(self.log_weighted_densities(points)).mean())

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
        cov = (cluster_weights @ self.covariances.reshape(self.n_clusters, d * d)).reshape(T, d, d)
        cov += np.swapaxes(offsets * cluster_weights[:, :, None], 1, 2) @ offsets
        return mean, _symmetrised(cov)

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
        """Fit by EM (full covariances, one initialisation), deterministic given the seed.

        When ``previous`` has the same number of clusters and dimension, EM starts from its weights,
        means and precisions (a warm start: consecutive iterations refit in a few EM steps; scikit-learn's
        iteration, vectorised over the clusters, :func:`_warm_em`); otherwise scikit-learn's EM from k-means.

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
            return _warm_em(np.ascontiguousarray(points), previous.weights / previous.weights.sum(), previous.means,
                            0.5 * (precisions + np.swapaxes(precisions, 1, 2)), max_iterations, tolerance,
                            reg_covar)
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


_ILL_DEFINED = ("fitting the mixture failed because some clusters have an ill-defined empirical covariance "
                "(for instance caused by singleton or collapsed points); decrease the number of clusters, "
                "increase reg_covar, or scale the points")


_NEGLIGIBLE = 1e-100
_WHITENING_BLOCKS = 4
_POINTS_PER_CHUNK = 128


def _precision_cholesky(covariances: np.ndarray) -> np.ndarray:
    """(K, d, d) upper-triangular P_k = L_k⁻ᵀ with L_k L_kᵀ = Σ_k (so P_k P_kᵀ = Σ_k⁻¹).

    Raises:
        np.linalg.LinAlgError: some Σ_k is not positive definite.
    """
    lower = np.linalg.cholesky(covariances)
    upper = np.empty_like(lower)
    for k in range(lower.shape[0]):  # LAPACK's triangular inverse, a quarter of a general solve's work
        inverse, info = dtrtri(lower[k], lower=1)
        if info != 0:
            raise np.linalg.LinAlgError(f"cluster {k}'s Cholesky factor is singular")
        upper[k] = inverse.T
    return upper


def _symmetrised(matrices: np.ndarray) -> np.ndarray:
    """0.5 (A + Aᵀ) of (..., d, d), with one temporary."""
    out = matrices + np.swapaxes(matrices, -1, -2)
    out *= 0.5
    return out


def _log_sum_exp(log_values: np.ndarray) -> np.ndarray:
    """log Σ_k exp(a_pk) per row of (P, K), shifted by the row's maximum (scipy's logsumexp without its
    generality, which costs more than the sum at P = 2000, K = 20)."""
    largest = log_values.max(axis=1)
    shift = np.where(np.isfinite(largest), largest, 0.0)
    with np.errstate(divide="ignore"):
        return np.log(np.exp(log_values - shift[:, None]).sum(axis=1)) + shift


def _log_weighted_densities(points: np.ndarray, weights: np.ndarray, means: np.ndarray,
                            precision_cholesky: np.ndarray) -> np.ndarray:
    """log(w_k N(x_p; μ_k, Σ_k)), (P, K), from points (P, d) and P_k (K, d, d) of :func:`_precision_cholesky`.

    The whitened residuals (x_p − μ_k) P_k = [1, x_p] [−μ_k P_k; P_k] of every point under every cluster
    are products of the points, with a leading 1, and one (d+1, K d) matrix. P_k is upper triangular, so
    whitened coordinates j < hi need only the points' first hi coordinates: the product runs in
    _WHITENING_BLOCKS column blocks, each on the rows it needs (with 4 blocks about 63 % of the full product's work).
    """
    K, d = means.shape
    P = points.shape[0]
    augmented = np.empty((P, d + 1))
    augmented[:, 0] = 1.0
    augmented[:, 1:] = points
    factors = np.empty((d + 1, K, d))  # [−μ_k P_k; P_k] side by side
    factors[0] = -np.einsum("kd,kde->ke", means, precision_cholesky)
    factors[1:] = np.swapaxes(precision_cholesky, 0, 1)
    squared = np.zeros((P, K))
    edges = np.linspace(0, d, min(_WHITENING_BLOCKS, d) + 1).round().astype(int)
    blocks = [(high, np.ascontiguousarray(factors[:high + 1, :, low:high]).reshape(high + 1, K * (high - low)))
              for low, high in zip(edges[:-1], edges[1:])]
    # A few hundred points at a time, so that the (points, K, block) residuals stay in cache.
    for start in range(0, P, _POINTS_PER_CHUNK):
        stop = min(start + _POINTS_PER_CHUNK, P)
        for high, block in blocks:
            whitened = (augmented[start:stop, :high + 1] @ block).reshape(stop - start, K, -1)
            squared[start:stop] += np.einsum("pkd,pkd->pk", whitened, whitened)
    log_det_precision = np.log(np.diagonal(precision_cholesky, axis1=1, axis2=2)).sum(axis=1)  # (K,)
    log_density = -0.5 * squared + log_det_precision[None, :] - 0.5 * d * np.log(2.0 * np.pi)
    with np.errstate(divide="ignore"):
        return log_density + np.log(weights)[None, :]


def _warm_em(points: np.ndarray, weights: np.ndarray, means: np.ndarray, precisions: np.ndarray,
             max_iterations: int, tolerance: float, reg_covar: float) -> GaussianMixtureModel:
    """EM for a full-covariance mixture from given weights (K,), means (K, d) and precisions (K, d, d).

    The same iteration as scikit-learn's ``GaussianMixture.fit`` started from ``weights_init``,
    ``means_init`` and ``precisions_init`` (its results to rounding): E-step, M-step (with the
    responsibilities' ``10 eps`` and ``reg_covar``), stop when the mean log-likelihood per point of
    the E-step changed by less than ``tolerance``; the parameters of the last M-step are returned.
    What scikit-learn computes and this does not need is left out: its checks of the initial
    precisions, its final E-step for labels, one cluster at a time in the E-step.
    """
    P, d = points.shape
    # scikit-learn's factor of a given precision: the upper-triangular U with U Uᵀ = Λ, from the
    # Cholesky factor of Λ with rows and columns reversed.
    try:
        precision_cholesky = np.linalg.cholesky(precisions[:, ::-1, ::-1])[:, ::-1, ::-1]
    except np.linalg.LinAlgError:
        raise ValueError(_ILL_DEFINED) from None
    lower_bound = -np.inf
    eps = 10.0 * np.finfo(np.float64).eps
    covariances = np.empty((means.shape[0], d, d))
    for _ in range(max_iterations):
        log_joint = _log_weighted_densities(points, weights, means, precision_cholesky)
        log_norm = _log_sum_exp(log_joint)
        previous_bound, lower_bound = lower_bound, float(log_norm.mean())
        with np.errstate(under="ignore"):
            responsibilities = np.exp(log_joint - log_norm[:, None])
        counts = responsibilities.sum(axis=0) + eps
        means = (responsibilities.T @ points) / counts[:, None]
        for k in range(means.shape[0]):
            # A point whose responsibility is below 1e-100 of the cluster's largest adds nothing a float64
            # sum could hold (the rest of the sum is at least that largest term's 1e100 times larger), and
            # such points are most of them: each point belongs to one or two of the clusters.
            weights_k = responsibilities[:, k]
            kept = np.flatnonzero(weights_k > _NEGLIGIBLE * weights_k.max())
            residuals = points[kept] - means[k]
            covariances[k] = ((residuals * weights_k[kept, None]).T @ residuals) / counts[k]
        covariances[:, np.arange(d), np.arange(d)] += reg_covar
        weights = counts / counts.sum()
        try:
            precision_cholesky = _precision_cholesky(covariances)
        except np.linalg.LinAlgError:
            raise ValueError(_ILL_DEFINED) from None
        if abs(lower_bound - previous_bound) < tolerance:
            break
    mixture = GaussianMixtureModel(weights=weights, means=means, covariances=covariances)
    # The same function of the same covariances as the property would compute: the same bits.
    mixture.__dict__["precision_cholesky"] = precision_cholesky
    return mixture
