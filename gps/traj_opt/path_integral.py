"""PI²: reward-weighted re-estimation of a controller's open-loop term and covariance from its samples.

Per time step t, sample i of N gets the weight w_it = softmax_i(−S_it / η_t) of its cost-to-go
S_it = Σ_{τ≥t} l_iτ. The temperature η_t is the minimiser of the REPS dual

    g_t(η) = η ε + η log( (1/N) Σ_i exp(−(S_it − min_j S_jt) / η) ) + const,

whose derivative is ε − KL(w_t ‖ uniform): at the minimiser the weights are exactly ε nats from
uniform (when ε < log N; otherwise at the lowest temperature allowed). With the feedback gains K
kept, the sampled open-loop terms δ_it = k_t + L_t ε_it (L_t L_tᵀ = Σ_t, ε_it the sample's stored
standard-normal noise: what the controller added to K x) are averaged with those weights into the
new k_t (by default less their unweighted mean deviation, ``PathIntegralConfig.centred``), and
their weighted scatter re-estimates Σ_t (Theodorou et al. 2010; Stulp & Sigaud 2012;
the dual as in REPS, Peters et al. 2010).

The temperatures of all time steps are found by one bounded L-BFGS-B minimisation
(``scipy.optimize.minimize``) of Σ_t g_t, which is separable in t, in the coordinates
θ_t = log(η_t / s_t), s_t the spread (max − min) of the step's costs-to-go, so that the problem is
as well scaled for a cost of 1 as for one of 10⁴. A few safeguarded Newton steps on each
g_t'(θ) = 0 then polish the result (the dual is one-dimensional per step and its second derivative
is in closed form), so that the bound holds to rounding rather than to the optimiser's tolerance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from gps.checks import fraction, non_negative, require
from gps.config import Config

# Bounds of θ = log(η / s): from weights on the best sample alone to (almost) uniform ones.
_MIN_LOG_TEMPERATURE = np.log(1e-6)
_MAX_LOG_TEMPERATURE = np.log(1e6)


@dataclass(frozen=True)
class PathIntegralConfig(Config):
    """Settings of the PI² update.

    Args:
        kl_bound: ε, KL(w_t ‖ uniform) allowed per time step, nats (> 0; at or above log N the
            weights are as peaked as the temperature's lower bound allows).
        covariance_damping: d > 0: the reference code's rule, Σ_new = m^(1/d) Σ_old with
            m = tr(Σ_old⁻¹ Σ_w) / dU the weighted scatter's scale relative to Σ_old (d = 1: the
            fitted scale; larger d keeps exploration longer). d = 0: the weighted scatter Σ_w
            itself, mixed with Σ_old as below.
        covariance_mixing: β in (0, 1], only with d = 0: Σ_new = (1 − β) Σ_w + β Σ_old, which keeps
            Σ_new positive definite when fewer effective samples than actions carry the weight.
        min_covariance_scale: the damped scale m^(1/d) is at least this (> 0), so that exploration
            cannot collapse in one update.
        centred: k_new = k + Σ_i (w_i − 1/N) (δ_i − k): the samples' own mean deviation is taken out
            of the new mean (a control variate), so that weights carrying no information (uniform)
            leave k exactly where it was; False: the reference's k_new = Σ_i w_i δ_i, which moves k
            by the noise's sample mean (of variance Σ/N) even then.
    """

    kl_bound: float = 1.0
    covariance_damping: float = 2.0
    covariance_mixing: float = 0.1
    min_covariance_scale: float = 0.5
    centred: bool = True

    def __post_init__(self) -> None:
        super().__post_init__()
        require(self.kl_bound > 0, f"PathIntegralConfig.kl_bound must be > 0 nats, got {self.kl_bound}")
        non_negative("PathIntegralConfig.covariance_damping", self.covariance_damping)
        fraction("PathIntegralConfig.covariance_mixing", self.covariance_mixing)
        fraction("PathIntegralConfig.min_covariance_scale", self.min_covariance_scale)


def costs_to_go(step_costs: np.ndarray) -> np.ndarray:
    """S_it = Σ_{τ≥t} l_iτ of per-step costs l (N, T), (N, T)."""
    return np.flip(np.cumsum(np.flip(step_costs, axis=1), axis=1), axis=1)


def _spread(cost_to_go: np.ndarray) -> np.ndarray:
    """(T,) max − min of S over samples; 1 where the costs are all equal (any temperature gives uniform weights)."""
    spread = cost_to_go.max(axis=0) - cost_to_go.min(axis=0)
    return np.where(spread > 0, spread, 1.0)


def _scaled_advantages(cost_to_go: np.ndarray) -> np.ndarray:
    """a_it = −(S_it − min_j S_jt) / s_t ∈ [−1, 0], (T, N)."""
    S = cost_to_go.T
    return -(S - S.min(axis=1, keepdims=True)) / _spread(cost_to_go)[:, None]


def _weights_and_moments(a: np.ndarray, theta: np.ndarray):
    """Weights (T, N) at θ, their KL from uniform (T,), log Z (T,) and the weighted variance of a/η (T,)."""
    beta = a * np.exp(-theta)[:, None]  # a / η in scaled units, ≤ 0 with its maximum 0
    shifted = beta - beta.max(axis=1, keepdims=True)
    w = np.exp(shifted)
    total = w.sum(axis=1, keepdims=True)
    w /= total
    N = a.shape[1]
    log_mean = np.log(total[:, 0] / N) + beta.max(axis=1)  # log (1/N) Σ exp(a/η)
    mean_beta = (w * beta).sum(axis=1)
    kl = mean_beta - log_mean
    variance = (w * (beta - mean_beta[:, None]) ** 2).sum(axis=1)
    return w, np.maximum(kl, 0.0), log_mean, variance


def temperatures(cost_to_go: np.ndarray, kl_bound: float, polish_steps: int = 20) -> np.ndarray:
    """η_t (T,) minimising the dual g_t, in the costs' units.

    Args:
        cost_to_go: S (N, T).
        kl_bound: ε, nats per step.
        polish_steps: safeguarded Newton steps per time step after the L-BFGS-B solve.
    """
    a = _scaled_advantages(cost_to_go)
    T = a.shape[0]

    def dual(theta: np.ndarray):
        eta = np.exp(theta)
        _, kl, log_mean, _ = _weights_and_moments(a, theta)
        value = eta * kl_bound + eta * log_mean
        return float(value.sum()), eta * (kl_bound - kl)  # dg/dθ = η dg/dη = η (ε − KL)

    bounds = [(_MIN_LOG_TEMPERATURE, _MAX_LOG_TEMPERATURE)] * T
    start = np.zeros(T)  # η = the spread of the costs-to-go
    result = minimize(dual, start, jac=True, method="L-BFGS-B", bounds=bounds,
                      options={"maxiter": 500, "ftol": 1e-14, "gtol": 1e-12})
    theta = np.clip(result.x, _MIN_LOG_TEMPERATURE, _MAX_LOG_TEMPERATURE)
    # Where even the sharpest weights allowed stay within ε (few samples, ties) the bound is inactive.
    _, sharpest, _, _ = _weights_and_moments(a, np.full(T, _MIN_LOG_TEMPERATURE))
    inactive = sharpest <= kl_bound
    # Newton on h(θ) = KL(θ) − ε, which decreases in θ (dKL/dθ = −Var_w(a/η)), vectorised over t; a
    # step (at most 1 in θ) leaving the bracket that the signs of h give is replaced by its midpoint.
    low = np.full(T, _MIN_LOG_TEMPERATURE)
    high = np.full(T, _MAX_LOG_TEMPERATURE)
    for _ in range(polish_steps):
        _, kl, _, variance = _weights_and_moments(a, theta)
        h = kl - kl_bound
        low = np.where(h > 0, theta, low)
        high = np.where(h <= 0, theta, high)
        with np.errstate(divide="ignore", invalid="ignore"):
            candidate = theta + np.clip(np.where(variance > 0, h / variance, np.inf), -1.0, 1.0)
        theta = np.where((candidate >= low) & (candidate <= high), candidate, 0.5 * (low + high))
    theta = np.where(inactive, _MIN_LOG_TEMPERATURE, theta)
    return np.exp(theta) * _spread(cost_to_go)


def path_integral_weights(cost_to_go: np.ndarray, temperature: np.ndarray) -> np.ndarray:
    """w_it = softmax_i(−S_it / η_t), (N, T)."""
    exponent = -(cost_to_go - cost_to_go.min(axis=0)) / np.asarray(temperature)[None, :]
    w = np.exp(exponent - exponent.max(axis=0))
    return w / w.sum(axis=0)


def weights_kl(weights: np.ndarray) -> np.ndarray:
    """KL(w_t ‖ uniform) = Σ_i w_it log(N w_it), (T,) of weights (N, T)."""
    N = weights.shape[0]
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(weights > 0, weights * np.log(N * weights), 0.0)
    return terms.sum(axis=0)


@dataclass(frozen=True)
class PathIntegralResult:
    """One PI² update of a controller's open-loop term and covariance.

    Args:
        k: (T, dU) the weighted mean of the sampled open-loop terms.
        cov: (T, dU, dU) the new covariance.
        temperature: η_t (T,), in the costs' units.
        weights: (N, T).
        weight_kl: (T,) KL(w_t ‖ uniform), nats.
    """

    k: np.ndarray
    cov: np.ndarray
    temperature: np.ndarray
    weights: np.ndarray
    weight_kl: np.ndarray

    @property
    def effective_samples(self) -> np.ndarray:
        """(T,) 1 / Σ_i w_it², between 1 and N."""
        return 1.0 / (self.weights ** 2).sum(axis=0)


def open_loop_samples(k: np.ndarray, chol: np.ndarray, noise: np.ndarray) -> np.ndarray:
    """δ_it = k_t + L_t ε_it: the open-loop part u − K x of each sampled action, before clipping, (N, T, dU).

    Args:
        k: (T, dU); chol: L (T, dU, dU), lower; noise: ε (N, T, dU), standard normal (as sampled).
    """
    return k[None] + np.einsum("tij,ntj->nti", chol, noise)


def pi2_update(open_loop: np.ndarray, cost_to_go: np.ndarray, old_k: np.ndarray, cov: np.ndarray,
               config: PathIntegralConfig, temperature: np.ndarray | None = None) -> PathIntegralResult:
    """The PI² estimate of k and Σ from N samples.

    Args:
        open_loop: δ (N, T, dU), the samples' open-loop terms (:func:`open_loop_samples`).
        old_k: k (T, dU), the open-loop term the samples were drawn around.
        cost_to_go: S (N, T), what the weights rank.
        cov: Σ_old (T, dU, dU), the covariance the samples were drawn with (the damped rule scales it).
        config: the bound and the covariance rule.
        temperature: η (T,) to use instead of the dual's solution (PILQR: found on the full cost).
    """
    N, T, dU = open_loop.shape
    if cost_to_go.shape != (N, T):
        raise ValueError(f"cost_to_go must be ({N}, {T}), got {cost_to_go.shape}")
    if temperature is None:
        temperature = temperatures(cost_to_go, config.kl_bound)
    weights = path_integral_weights(cost_to_go, temperature)
    weighted_mean = np.einsum("nt,nti->ti", weights, open_loop)
    k = weighted_mean - open_loop.mean(axis=0) + old_k if config.centred else weighted_mean
    deviation = open_loop - weighted_mean[None]  # the scatter is about the weighted mean either way
    scatter = np.einsum("nt,nti,ntj->tij", weights, deviation, deviation)
    if config.covariance_damping > 0:
        # m = tr(Σ_old⁻¹ Σ_w) / dU, from Σ_old's Cholesky factor (Σ_old is PD by construction).
        chol = np.linalg.cholesky(cov)
        eye = np.broadcast_to(np.eye(dU), cov.shape)
        inverse = np.linalg.solve(np.swapaxes(chol, -1, -2), np.linalg.solve(chol, eye))
        scale = np.einsum("tij,tji->t", inverse, scatter) / dU
        scale = np.maximum(np.power(np.maximum(scale, 0.0), 1.0 / config.covariance_damping),
                           config.min_covariance_scale)
        new_cov = scale[:, None, None] * cov
    else:
        beta = config.covariance_mixing
        new_cov = (1.0 - beta) * scatter + beta * cov
    new_cov = 0.5 * (new_cov + np.swapaxes(new_cov, -1, -2))
    return PathIntegralResult(k=k, cov=new_cov, temperature=np.asarray(temperature, dtype=np.float64),
                              weights=weights, weight_kl=weights_kl(weights))
