"""Tests for the dynamics fit: NIW conditioning, the GMM wrapper, the GMM prior, and fit_dynamics."""

from __future__ import annotations

import io

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from gps.dynamics import (DynamicsPrior, DynamicsPriorConfig, GaussianMixtureModel, NormalInverseWishart,
                          condition_on_inputs, fit_dynamics, fit_linear_gaussian, map_joint_gaussian)


def make_system(rng, T, dX, dU, time_variation=0.1):
    """A stable, slowly time-varying linear system: A (T-1, dX, dX), B (T-1, dX, dU), c (T-1, dX).

    Slow variation matters for the prior: the GMM pools tuples of all steps, so it can only supply
    the regression structure that nearby steps share (as in a real arm)."""
    base = rng.normal(size=(dX, dX)) / np.sqrt(dX)
    base *= 0.9 / np.max(np.abs(np.linalg.eigvals(base)))
    A = base + time_variation * rng.normal(size=(T - 1, dX, dX)) / np.sqrt(dX)
    B = rng.normal(size=(dX, dU)) + time_variation * rng.normal(size=(T - 1, dX, dU))
    c = 0.1 * rng.normal(size=(T - 1, dX))
    return A, B, c


def rollout(rng, system, N, noise_std):
    """N trajectories under random exciting actions: X (N, T, dX), U (N, T, dU)."""
    A, B, c = system
    T, dX, dU = A.shape[0] + 1, A.shape[1], B.shape[2]
    X = np.zeros((N, T, dX))
    U = rng.normal(size=(N, T, dU))
    X[:, 0] = rng.normal(size=(N, dX))
    for t in range(T - 1):  # simulation is sequential in time
        X[:, t + 1] = X[:, t] @ A[t].T + U[:, t] @ B[t].T + c[t] + noise_std * rng.normal(size=(N, dX))
    return X, U


def test_recovers_known_time_varying_system():
    rng = np.random.default_rng(0)
    T, dX, dU, N, noise_std = 10, 4, 2, 200, 0.05
    system = make_system(rng, T, dX, dU)
    X, U = rollout(rng, system, N, noise_std)
    A, B, c = system
    # Standard error of a regression coefficient ≤ noise_std / sqrt(N · λ_min(input covariance)); allow 6σ.
    inputs = np.concatenate([X[:, :-1], U[:, :-1]], axis=2)
    input_cov = np.einsum("nti,ntj->tij", inputs - inputs.mean(0), inputs - inputs.mean(0)) / N
    tolerance = 6 * noise_std / np.sqrt(N * np.linalg.eigvalsh(input_cov).min())
    offset_tolerance = tolerance * (1 + np.abs(inputs.mean(0)).sum(axis=1).max())
    for prior in (None, DynamicsPrior(DynamicsPriorConfig()).update(*rollout(rng, system, 20, noise_std), seed=0)):
        dynamics = fit_dynamics(X, U, prior, regularization=1e-6)
        assert dynamics.F.shape == (T, dX, dX + dU) and not dynamics.has_nan()
        np.testing.assert_allclose(dynamics.F[:-1, :, :dX], A, atol=tolerance)
        np.testing.assert_allclose(dynamics.F[:-1, :, dX:], B, atol=tolerance)
        np.testing.assert_allclose(dynamics.f[:-1], c, atol=offset_tolerance)
        noise_cov = noise_std ** 2 * np.eye(dX)
        # A variance estimate from N points has relative standard error sqrt(2 / N) = 0.1; allow 5σ.
        # With the prior, the Φ/(N + n0) term adds the pooled mixture's residual covariance (a strength-1
        # pseudo-observation), so allow more there.
        allowed = (0.5 if prior is None else 1.0) * noise_std ** 2
        np.testing.assert_allclose(dynamics.cov[:-1], np.broadcast_to(noise_cov, (T - 1, dX, dX)), atol=allowed)
        assert np.all(dynamics.F[-1] == 0) and np.all(dynamics.cov[-1] == 0)
        np.testing.assert_allclose(dynamics.cov, np.swapaxes(dynamics.cov, 1, 2))
        np.testing.assert_allclose(dynamics.x0_mean, X[:, 0].mean(axis=0))
        assert np.all(np.linalg.eigvalsh(dynamics.x0_cov) > 0)


def test_prior_rescues_fewer_samples_than_dimensions():
    rng = np.random.default_rng(1)
    T, dX, dU, N, noise_std = 20, 8, 3, 5, 0.01
    system = make_system(rng, T, dX, dU, time_variation=0.02)
    X, U = rollout(rng, system, N, noise_std)
    true_F = np.concatenate(system[:2], axis=2)
    # Plain regression: the (x, u) covariance of 5 points has rank ≤ 4 < 11.
    inputs = np.concatenate([X[:, :-1], U[:, :-1]], axis=2).swapaxes(0, 1)
    _, plain_cov = map_joint_gaussian(inputs)
    assert np.all(np.linalg.matrix_rank(plain_cov) <= N - 1)
    plain = fit_dynamics(X, U, None, regularization=1e-6)
    plain_error = np.abs(plain.F[:-1] - true_F).max()
    prior = DynamicsPrior(DynamicsPriorConfig())
    for iteration in range(3):  # earlier iterations' trajectories of the same system
        prior = prior.update(*rollout(rng, system, 10, noise_std), seed=iteration)
    with_prior = fit_dynamics(X, U, prior, regularization=1e-6)
    prior_error = np.abs(with_prior.F[:-1] - true_F).max()
    print(f"max |F - F_true|: plain regression {plain_error:.3f}, with GMM prior {prior_error:.3f}")
    assert not with_prior.has_nan()
    assert prior_error < 0.1
    assert not np.isfinite(plain_error) or plain_error > 10 * prior_error
    assert np.all(np.linalg.eigvalsh(with_prior.cov[:-1]) > 0)


def test_moment_match_against_brute_force():
    rng = np.random.default_rng(2)
    K, d, T, N = 3, 2, 4, 3
    factors = rng.normal(size=(K, d, d))
    mixture = GaussianMixtureModel(weights=np.array([0.2, 0.5, 0.3]), means=rng.normal(size=(K, d)) * 2,
                                   covariances=factors @ np.swapaxes(factors, 1, 2) + 0.1 * np.eye(d))
    points = rng.normal(size=(T, N, d)) * 2
    mean, cov = mixture.moment_match(points)
    for t in range(T):
        weights = np.zeros(K)
        for n in range(N):
            joint = np.array([mixture.weights[k] * multivariate_normal(mixture.means[k], mixture.covariances[k]).pdf(
                points[t, n]) for k in range(K)])
            weights += joint / joint.sum() / N
        expected_mean = sum(weights[k] * mixture.means[k] for k in range(K))
        expected_cov = sum(weights[k] * (mixture.covariances[k] + np.outer(mixture.means[k] - expected_mean,
                                                                          mixture.means[k] - expected_mean))
                           for k in range(K))
        np.testing.assert_allclose(mean[t], expected_mean, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(cov[t], expected_cov, rtol=1e-10, atol=1e-12)


def test_prior_round_trip_reproduces_evaluate():
    rng = np.random.default_rng(3)
    system = make_system(rng, 12, 3, 2)
    prior = DynamicsPrior(DynamicsPriorConfig(max_trajectories=8, strength=2.0))
    for iteration in range(2):
        prior = prior.update(*rollout(rng, system, 5, 0.05), seed=iteration)
    buffer = io.BytesIO()
    np.savez(buffer, **prior.to_arrays(prefix="condition0_"))
    buffer.seek(0)
    with np.load(buffer, allow_pickle=False) as arrays:
        restored = DynamicsPrior.from_arrays(arrays, prefix="condition0_")
    assert restored.config == prior.config and restored.X.shape == (8, 12, 3)
    X, U = rollout(rng, system, 4, 0.05)
    for original, copy in zip(prior.evaluate(X, U), restored.evaluate(X, U)):
        assert np.array_equal(original, copy)
    empty = DynamicsPrior.from_arrays(DynamicsPrior(DynamicsPriorConfig()).to_arrays())
    assert not empty.is_fitted
    with pytest.raises(ValueError, match="empty"):
        empty.evaluate(X, U)


def test_prior_none_is_plain_regression_and_survives_a_checkpoint():
    rng = np.random.default_rng(5)
    system = make_system(rng, 10, 3, 2)
    none = DynamicsPrior(DynamicsPriorConfig(prior="none"))
    for iteration in range(2):
        none = none.update(*rollout(rng, system, 6, 0.05), seed=iteration)
    assert not none.is_fitted and none.X is None  # no buffer, no mixture
    X, U = rollout(rng, system, 6, 0.05)
    assert none.evaluate(X, U) is None
    plain = fit_dynamics(X, U, None)
    through_config = fit_dynamics(X, U, none)
    for name in ("F", "f", "cov"):
        assert np.array_equal(getattr(plain, name), getattr(through_config, name))
    gmm = DynamicsPrior(DynamicsPriorConfig()).update(*rollout(rng, system, 6, 0.05), seed=0)
    assert not np.array_equal(fit_dynamics(X, U, gmm).F, plain.F)  # the GMM prior does change the fit
    buffer = io.BytesIO()
    np.savez(buffer, **none.to_arrays())
    buffer.seek(0)
    with np.load(buffer, allow_pickle=False) as arrays:
        assert DynamicsPrior.from_arrays(arrays).config.prior == "none"
    with pytest.raises(ValueError, match=r"prior must be one of \['gmm', 'none', 'physics', 'gmm\+physics'\], got 'linear'"):
        DynamicsPriorConfig(prior="linear")


def test_a_single_cluster_prior_is_the_same_gaussian_at_every_step():
    rng = np.random.default_rng(6)
    system = make_system(rng, 12, 3, 2)
    prior = DynamicsPrior(DynamicsPriorConfig(max_clusters=1, min_points_per_cluster=1))
    prior = prior.update(*rollout(rng, system, 8, 0.05), seed=0)
    assert prior.mixture.n_clusters == 1
    mean, scatter, _, _ = prior.evaluate(*rollout(rng, system, 4, 0.05))
    np.testing.assert_allclose(mean, np.broadcast_to(mean[0], mean.shape), rtol=1e-12)
    np.testing.assert_allclose(scatter, np.broadcast_to(scatter[0], scatter.shape), rtol=1e-12)


def test_warm_started_refit_is_deterministic():
    rng = np.random.default_rng(4)
    system = make_system(rng, 15, 3, 2)
    batches = [rollout(rng, system, 6, 0.05) for _ in range(3)]
    config = DynamicsPriorConfig(max_trajectories=12, min_points_per_cluster=20, max_clusters=4)

    def chain():
        prior, mixtures = DynamicsPrior(config), []
        for seed, (X, U) in enumerate(batches):
            prior = prior.update(X, U, seed=seed)
            mixtures.append(prior.mixture)
        return prior, mixtures

    first, first_mixtures = chain()
    second, second_mixtures = chain()
    assert [m.n_clusters for m in first_mixtures] == [4, 4, 4]  # K unchanged: refits 2 and 3 are warm
    for a, b in zip(first_mixtures, second_mixtures):
        for key, value in a.to_arrays().items():
            assert np.array_equal(value, b.to_arrays()[key])
    # The warm refit is as good as a cold fit of the same points.
    points = (np.concatenate([np.concatenate([X[:, :-1], U[:, :-1], X[:, 1:]], axis=2).reshape(-1, 8)
                              for X, U in batches]) - first.tuple_mean) / first.tuple_std
    cold = GaussianMixtureModel.fit(points, 4, seed=0)
    assert first.mixture.mean_log_likelihood(points) > cold.mean_log_likelihood(points) - 0.5


def test_warm_start_reseeds_a_dead_cluster():
    rng = np.random.default_rng(6)
    points = np.concatenate([rng.normal(size=(100, 2)) - 3, rng.normal(size=(100, 2)) + 3])
    fitted = GaussianMixtureModel.fit(points, 3, seed=0)
    dead = GaussianMixtureModel(weights=np.array([0.5, 0.5, 1e-17]), means=fitted.means,
                                covariances=np.concatenate([fitted.covariances[:2], 1e-6 * np.eye(2)[None]]))
    refit = GaussianMixtureModel.fit(points, 3, seed=0, previous=dead)
    assert refit.weights.min() * len(points) > 1.0


def test_niw_conditional_against_closed_form():
    rng = np.random.default_rng(5)
    T, N, d_in, d_out, regularization = 2, 6, 3, 2, 1e-3
    d = d_in + d_out
    points = rng.normal(size=(T, N, d))
    factors = rng.normal(size=(T, d, d))
    prior = NormalInverseWishart(mean=rng.normal(size=(T, d)), scatter=factors @ np.swapaxes(factors, 1, 2),
                                 mean_count=np.array([1.0, 2.5]), scatter_count=np.array([0.5, 3.0]))
    conditional = fit_linear_gaussian(points, d_in, prior, regularization)
    for t in range(T):
        mean = points[t].mean(axis=0)
        empirical = (points[t] - mean).T @ (points[t] - mean) / N
        m, n0 = prior.mean_count[t], prior.scatter_count[t]
        sigma = (N * empirical + prior.scatter[t]
                 + N * m / (N + m) * np.outer(mean - prior.mean[t], mean - prior.mean[t])) / (N + n0)
        sigma[:d_in, :d_in] += regularization * np.eye(d_in)
        gain = sigma[d_in:, :d_in] @ np.linalg.inv(sigma[:d_in, :d_in])
        np.testing.assert_allclose(conditional.gain[t], gain, rtol=1e-10)
        np.testing.assert_allclose(conditional.offset[t], mean[d_in:] - gain @ mean[:d_in], rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(conditional.cov[t], sigma[d_in:, d_in:] - gain @ sigma[:d_in, d_in:],
                                   rtol=1e-10, atol=1e-12)
    # Without a prior and with N > d the conditional is ordinary least squares with an intercept.
    points = rng.normal(size=(T, 40, d))
    plain = fit_linear_gaussian(points, d_in)
    for t in range(T):
        design = np.c_[points[t, :, :d_in], np.ones(40)]
        solution = np.linalg.lstsq(design, points[t, :, d_in:], rcond=None)[0]
        np.testing.assert_allclose(plain.gain[t], solution[:d_in].T, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(plain.offset[t], solution[d_in], rtol=1e-9, atol=1e-12)
    with pytest.raises(ValueError, match="singular"):
        condition_on_inputs(np.zeros((1, 3)), np.zeros((1, 3, 3)), 2)


def test_errors_name_the_problem():
    X, U = np.zeros((3, 5, 2)), np.zeros((3, 5, 1))
    X[1, 2, 0] = np.nan
    with pytest.raises(ValueError, match="X contains NaN"):
        fit_dynamics(X, U, None)
    with pytest.raises(ValueError, match="min_points_per_cluster"):
        DynamicsPriorConfig(min_points_per_cluster=0)
    with pytest.raises(ValueError, match="strength"):
        DynamicsPriorConfig(strength=-1.0)
    with pytest.raises(ValueError, match="max_trajectories"):
        DynamicsPriorConfig(max_trajectories=2.5)
