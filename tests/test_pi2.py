"""PI²: the temperature's dual against its closed form, the weighted re-estimation of k and Σ, and the
algorithm end to end on the point mass (learning, resume, bad settings)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gps.traj_opt.path_integral import (PathIntegralConfig, costs_to_go, open_loop_samples, path_integral_weights,
                                        pi2_update, temperatures, weights_kl)
from tests.run_records import point_mass_experiment, refused_point_mass_setting, run_experiment, straight_and_resumed


def random_costs(seed: int, N: int = 12, T: int = 30, scale: float = 50.0) -> np.ndarray:
    return np.random.default_rng(seed).gamma(2.0, scale, (N, T))


def dual(eta: float, S: np.ndarray, kl_bound: float) -> float:
    """The REPS dual of one step in its textbook form, g(η) = ηε + η log mean exp(−S/η) (shifted by min S)."""
    shifted = S - S.min()
    return eta * kl_bound + eta * np.log(np.mean(np.exp(-shifted / eta))) - S.min()


def test_costs_to_go_sum_the_remaining_steps():
    l = np.arange(12.0).reshape(2, 6)
    S = costs_to_go(l)
    np.testing.assert_array_equal(S[:, 0], l.sum(axis=1))
    np.testing.assert_array_equal(S[:, -1], l[:, -1])
    np.testing.assert_array_equal(S[1, 2], l[1, 2:].sum())


@pytest.mark.parametrize("kl_bound", [0.1, 0.5, 1.0, 2.0])
@pytest.mark.parametrize("scale", [1e-2, 50.0, 1e4])
def test_the_weights_are_exactly_the_bound_from_uniform_at_the_found_temperature(kl_bound, scale):
    S = costs_to_go(random_costs(1, scale=scale))
    eta = temperatures(S, kl_bound)
    kl = weights_kl(path_integral_weights(S, eta))
    np.testing.assert_allclose(kl, kl_bound, rtol=0, atol=1e-9)
    # ... and each η is the minimiser of its step's dual (a convex function of η).
    for t in (0, 7, S.shape[1] - 1):
        value = dual(eta[t], S[:, t], kl_bound)
        assert value <= dual(eta[t] * 1.01, S[:, t], kl_bound) and value <= dual(eta[t] / 1.01, S[:, t], kl_bound)


def test_a_bound_beyond_log_n_puts_the_weight_on_the_best_sample():
    S = costs_to_go(random_costs(2, N=5))
    w = path_integral_weights(S, temperatures(S, kl_bound=np.log(5) + 0.5))
    np.testing.assert_allclose(w.max(axis=0), 1.0, atol=1e-12)
    np.testing.assert_array_equal(w.argmax(axis=0), S.argmin(axis=0))


def antithetic_noise(rng, N: int, T: int, dU: int) -> np.ndarray:
    half = rng.standard_normal((N // 2, T, dU))
    return np.concatenate([half, -half])


@pytest.mark.parametrize("centred", [True, False])
def test_uniform_costs_leave_k_unchanged_and_weigh_every_sample_alike(centred):
    """Centred: whatever the noise; the reference's estimate: when the noise's sample mean is zero."""
    rng = np.random.default_rng(3)
    N, T, dU = 8, 10, 3
    k = rng.standard_normal((T, dU))
    cov = np.broadcast_to(np.diag([0.5, 1.0, 2.0]), (T, dU, dU)).copy()
    noise = rng.standard_normal((N, T, dU)) if centred else antithetic_noise(rng, N, T, dU)
    delta = open_loop_samples(k, np.linalg.cholesky(cov), noise)
    result = pi2_update(delta, np.full((N, T), 7.0), k, cov, PathIntegralConfig(kl_bound=1.0, centred=centred))
    np.testing.assert_allclose(result.weights, 1.0 / N, rtol=1e-14)
    np.testing.assert_allclose(result.k, k, atol=1e-14)
    np.testing.assert_allclose(result.weight_kl, 0.0, atol=1e-14)


def test_the_update_is_the_weighted_mean_and_the_damped_scatter():
    rng = np.random.default_rng(4)
    N, T, dU = 6, 4, 2
    delta = rng.standard_normal((N, T, dU))
    S = costs_to_go(rng.uniform(0.0, 5.0, (N, T)))
    cov = np.broadcast_to(np.array([[2.0, 0.3], [0.3, 1.0]]), (T, dU, dU)).copy()
    k = rng.standard_normal((T, dU))
    for damping, centred in ((1.0, False), (2.0, False), (2.0, True)):
        config = PathIntegralConfig(kl_bound=0.5, covariance_damping=damping, min_covariance_scale=1e-6,
                                    centred=centred)
        result = pi2_update(delta, S, k, cov, config)
        eta = temperatures(S, 0.5)
        for t in range(T):
            w = np.exp(-(S[:, t] - S[:, t].min()) / eta[t])
            w /= w.sum()
            mean = w @ delta[:, t]
            scatter = (w[:, None, None] * np.einsum("ni,nj->nij", delta[:, t] - mean, delta[:, t] - mean)).sum(0)
            scale = np.trace(np.linalg.solve(cov[t], scatter)) / dU
            expected = mean - delta[:, t].mean(axis=0) + k[t] if centred else mean
            np.testing.assert_allclose(result.k[t], expected, atol=1e-12)
            np.testing.assert_allclose(result.cov[t], scale ** (1.0 / damping) * cov[t], rtol=1e-10)
    full = pi2_update(delta, S, k, cov, PathIntegralConfig(kl_bound=0.5, covariance_damping=0.0,
                                                           covariance_mixing=0.25, centred=False))
    w = full.weights[:, 0]
    d = delta[:, 0] - full.k[0]
    np.testing.assert_allclose(full.cov[0], 0.75 * np.einsum("n,ni,nj->ij", w, d, d) + 0.25 * cov[0], atol=1e-12)


def test_the_damped_scale_has_a_floor():
    N, T, dU = 4, 3, 2
    delta = np.zeros((N, T, dU))  # every sample at the mean: no scatter at all
    cov = np.broadcast_to(np.eye(dU), (T, dU, dU)).copy()
    result = pi2_update(delta, costs_to_go(np.arange(12.0).reshape(N, T)), np.zeros((T, dU)), cov,
                        PathIntegralConfig(min_covariance_scale=0.3))
    np.testing.assert_allclose(result.cov, 0.3 * cov)


@pytest.mark.parametrize("kwargs, message", [
    ({"kl_bound": 0.0}, "kl_bound must be > 0"),
    ({"covariance_damping": -1.0}, "covariance_damping must be >= 0"),
    ({"covariance_mixing": 0.0}, "covariance_mixing must be in"),
    ({"min_covariance_scale": 2.0}, "min_covariance_scale must be in"),
    ({"kl_bound": float("nan")}, "expected a finite number"),
    ({"centred": 1}, "centred: expected true or false"),
])
def test_bad_pi2_settings_are_refused(kwargs, message):
    with pytest.raises((ValueError, TypeError), match=message):
        PathIntegralConfig(**kwargs)


# -- the algorithm on the point mass --------------------------------------------------------------------------


def test_pi2_lowers_the_point_mass_cost_with_its_gains_fixed(tmp_path):
    from gps.algorithms.pi2 import PI2
    from gps.experiment import load_experiment
    from gps.run_folder import checkpoint_path

    exp = point_mass_experiment(tmp_path, "pi2", 8)
    run_dir = tmp_path / "run"
    history = run_experiment(exp, run_dir)
    first, last = history[0], history[-1]
    assert np.mean(last["cost"]) < 0.25 * np.mean(first["cost"])
    assert all(np.allclose(r["pi2_weight_kl"], 1.0, atol=1e-6) for r in history)  # the bound is active
    config, _ = load_experiment(exp)
    algorithm = PI2(config.algorithm, config.task.build())
    initial = algorithm.initial_state().local.controllers
    final = algorithm.load_checkpoint(checkpoint_path(run_dir, 7)).local.controllers
    for before, after in zip(initial, final):
        np.testing.assert_array_equal(after.K, before.K)
        assert not np.allclose(after.k, before.k)


@pytest.mark.parametrize("algorithm", ["pi2"])
def test_an_interrupted_pi2_run_resumes_bit_identically(tmp_path, algorithm):
    straight_and_resumed(tmp_path, point_mass_experiment(tmp_path, algorithm, 3), 3)


def test_a_bad_pi2_setting_is_one_line(tmp_path, capsys):
    assert "kl_bound must be > 0" in refused_point_mass_setting(tmp_path, capsys, "pi2", "algorithm.pi2.kl_bound=-1")
