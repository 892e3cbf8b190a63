"""Tests of the C-step: forward pass, KL, LQR backward pass, dual search on η, step size."""

from __future__ import annotations

import re

import numpy as np
import pytest
import scipy.linalg

from gps.controllers.linear_gaussian import LinearGaussianController
from gps.costs.base import QuadraticCost
from gps.dynamics.linear_gaussian import LinearGaussianDynamics
from gps.errors import ConfigError
from gps.traj_opt import (ControllerBatch, CostBatch, DynamicsBatch, KLConstrainedLQR, StepSizeConfig,
                          TrajOptError, adapt_step_mult, expected_cost, forward_pass, kl_backward_pass, kl_target,
                          trajectory_kl)
from gps.traj_opt.step_size import rejected_step_mult, rejected_steps
from gps.traj_opt.lqr import homogeneous_cost, homogeneous_dynamics, kl_cost, lqr_backward

DT = 0.05


def double_integrator(damping: float = 0.5):
    """Damped planar double integrator: x = [position (2); velocity (2)], u = acceleration (2)."""
    eye = np.eye(2)
    A = np.block([[eye, DT * eye], [np.zeros((2, 2)), (1 - damping * DT) * eye]])
    B = np.vstack([np.zeros((2, 2)), DT * eye])
    return A, B


def make_dynamics(T: int, A: np.ndarray, B: np.ndarray, noise: float = 1e-3, x0=None, x0_var: float = 1e-2,
                  drift: np.ndarray | None = None) -> LinearGaussianDynamics:
    dX = A.shape[0]
    F = np.broadcast_to(np.concatenate([A, B], axis=1), (T, dX, dX + B.shape[1])).copy()
    f = np.zeros((T, dX)) if drift is None else np.broadcast_to(drift, (T, dX)).copy()
    F[-1], f[-1] = 0.0, 0.0
    cov = np.broadcast_to(noise * np.eye(dX), (T, dX, dX)).copy()
    x0 = np.array([1.0, -0.5, 0.0, 0.2]) if x0 is None else x0
    return LinearGaussianDynamics(F=F, f=f, cov=cov, x0_mean=x0, x0_cov=x0_var * np.eye(dX))


def make_cost(T: int, state_weight, action_weight, target=None) -> QuadraticCost:
    state_weight, action_weight = np.atleast_1d(state_weight), np.atleast_1d(action_weight)
    C = np.broadcast_to(np.diag(np.r_[state_weight, action_weight]), (T, state_weight.size + action_weight.size,
                                                                     state_weight.size + action_weight.size)).copy()
    z_target = np.zeros(C.shape[-1]) if target is None else np.r_[target, np.zeros(action_weight.size)]
    c = -np.einsum("tij,j->ti", C, z_target)
    const = np.full(T, 0.5 * z_target @ C[0] @ z_target)
    return QuadraticCost(C=C, c=c, const=const)


def random_controller(rng, T: int, dU: int, dX: int, gain: float = 0.3, var: float = 0.2) -> LinearGaussianController:
    K = gain * rng.normal(size=(T, dU, dX))
    k = gain * rng.normal(size=(T, dU))
    A = rng.normal(size=(T, dU, dU))
    cov = var * (np.eye(dU) + 0.3 * A @ np.swapaxes(A, -1, -2) / dU)
    return LinearGaussianController.from_covariance(K, k, cov)


def simulate(dynamics: LinearGaussianDynamics, controller: LinearGaussianController, N: int, rng):
    """Sampled trajectories of the linear-Gaussian system: X (N, T, dX), U (N, T, dU)."""
    T, dX, dU = dynamics.T, dynamics.dX, dynamics.dU
    X, U = np.empty((N, T, dX)), np.empty((N, T, dU))
    x = rng.multivariate_normal(dynamics.x0_mean, dynamics.x0_cov, size=N)
    dyn_chol = np.linalg.cholesky(dynamics.cov[:-1] + 1e-300 * np.eye(dX))
    for t in range(T):  # sampling loop over time: the system is sequential
        u = controller.act(t, x, rng.normal(size=(N, dU)))
        X[:, t], U[:, t] = x, u
        if t < T - 1:
            x = np.concatenate([x, u], 1) @ dynamics.F[t].T + dynamics.f[t] + rng.normal(size=(N, dX)) @ dyn_chol[t].T
    return X, U


def log_density(controller: LinearGaussianController, X, U) -> np.ndarray:
    """log p(u_t | x_t) per sample and step, (N, T)."""
    diff = U - (np.einsum("tux,ntx->ntu", controller.K, X) + controller.k)
    maha = np.einsum("ntu,tuv,ntv->nt", diff, controller.inv_cov, diff)
    logdet = 2 * np.log(np.diagonal(controller.chol, axis1=-2, axis2=-1)).sum(-1)
    return -0.5 * (maha + logdet + controller.dU * np.log(2 * np.pi))


# (a) ------------------------------------------------------------------------------------------
def test_loose_bound_first_gain_matches_infinite_horizon_lqr():
    T = 300
    A, B = double_integrator()
    state_weight, action_weight = np.array([1.0, 2.0, 0.1, 0.1]), np.array([0.05, 0.02])
    dynamics = make_dynamics(T, A, B)
    cost = make_cost(T, state_weight, action_weight)
    reference = LinearGaussianController.from_covariance(np.zeros((T, 2, 4)), np.zeros((T, 2)),
                                                         np.broadcast_to(np.eye(2), (T, 2, 2)))
    solver = KLConstrainedLQR()
    result = solver.solve([dynamics], [cost], [reference], kl_target=np.array([1e9]), eta_init=np.array([1e-3]))
    assert result.eta[0] == pytest.approx(solver.min_eta)
    assert result.converged[0]

    P = scipy.linalg.solve_discrete_are(A, B, np.diag(state_weight), np.diag(action_weight))
    K_inf = -np.linalg.solve(np.diag(action_weight) + B.T @ P @ B, B.T @ P @ A)
    np.testing.assert_allclose(result.controllers[0].K[0], K_inf, rtol=1e-6, atol=1e-9)
    # The KL term at min_eta adds min_eta·P̄ = min_eta·I to the action cost; with it the match is exact.
    R = np.diag(action_weight) + solver.min_eta * np.eye(2)
    P = scipy.linalg.solve_discrete_are(A, B, np.diag(state_weight), R)
    np.testing.assert_allclose(result.controllers[0].K[0], -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A),
                               rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(result.controllers[0].k[0], 0.0, atol=1e-9)


# (b) ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("target_per_step", [0.05, 0.5, 3.0])
def test_tight_kl_target_is_met(target_per_step):
    rng = np.random.default_rng(1)
    T = 60
    A, B = double_integrator()
    dynamics = make_dynamics(T, A, B)
    cost = make_cost(T, [1.0, 1.0, 0.1, 0.1], [1e-2, 1e-2], target=[0.5, 0.5, 0.0, 0.0])
    reference = random_controller(rng, T, 2, 4)
    target = np.array([target_per_step * T])
    result = KLConstrainedLQR().solve([dynamics], [cost], [reference], kl_target=target, eta_init=np.array([1.0]))
    assert result.converged[0]
    assert abs(result.kl[0] - target[0]) <= 0.1 * target[0]
    assert result.backward_passes[0] == result.batched_passes <= 12
    # The reported KL is that of the returned controller.
    new = ControllerBatch.stack(result.controllers)
    kl = trajectory_kl(forward_pass(DynamicsBatch.stack([dynamics]), new), new, ControllerBatch.stack([reference]))
    np.testing.assert_allclose(kl, result.kl, rtol=1e-8)
    assert np.all(np.linalg.eigvalsh(result.controllers[0].cov) > 0)


def test_warm_start_needs_few_passes():
    rng = np.random.default_rng(2)
    T = 60
    A, B = double_integrator()
    dynamics, cost = make_dynamics(T, A, B), make_cost(T, [1.0, 1.0, 0.1, 0.1], [1e-2, 1e-2], [0.5, 0.5, 0, 0])
    reference = random_controller(rng, T, 2, 4)
    solver = KLConstrainedLQR()
    first = solver.solve([dynamics], [cost], [reference], np.array([30.0]), np.array([1.0]))
    again = solver.solve([dynamics], [cost], [reference], np.array([30.0]), first.eta)
    assert again.batched_passes == 1 and again.eta[0] == first.eta[0]


# (c) ------------------------------------------------------------------------------------------
def test_closed_form_kl_matches_monte_carlo():
    rng = np.random.default_rng(3)
    T, N = 12, 40000
    A, B = double_integrator()
    dynamics = make_dynamics(T, A, B, noise=1e-2, x0_var=0.1)
    new, reference = random_controller(rng, T, 2, 4), random_controller(rng, T, 2, 4, var=0.5)
    X, U = simulate(dynamics, new, N, rng)
    samples = (log_density(new, X, U) - log_density(reference, X, U)).sum(axis=1)
    new_b = ControllerBatch.stack([new])
    marginals = forward_pass(DynamicsBatch.stack([dynamics]), new_b)
    kl = trajectory_kl(marginals, new_b, ControllerBatch.stack([reference]))[0]
    assert abs(samples.mean() - kl) < 4 * samples.std() / np.sqrt(N)
    assert trajectory_kl(marginals, new_b, new_b)[0] == pytest.approx(0.0, abs=1e-10)


# (d) ------------------------------------------------------------------------------------------
def test_forward_marginals_match_monte_carlo():
    rng = np.random.default_rng(4)
    T, N = 15, 40000
    A, B = double_integrator()
    dynamics = make_dynamics(T, A, B, noise=1e-2, x0_var=0.1, drift=np.array([0.01, 0.0, -0.02, 0.03]))
    controller = random_controller(rng, T, 2, 4)
    marginals = forward_pass(DynamicsBatch.stack([dynamics]), ControllerBatch.stack([controller]))
    X, U = simulate(dynamics, controller, N, rng)
    Z = np.concatenate([X, U], axis=-1)
    mean = Z.mean(axis=0)
    std = np.sqrt(np.diagonal(marginals.cov[0], axis1=-2, axis2=-1))
    assert np.all(np.abs(mean - marginals.mean[0]) < 5 * std / np.sqrt(N))
    centred = Z - mean
    cov = np.einsum("nti,ntj->tij", centred, centred) / (N - 1)
    scale = std[:, :, None] * std[:, None, :]
    assert np.max(np.abs(cov - marginals.cov[0]) / scale) < 0.05


# (e) ------------------------------------------------------------------------------------------
def test_expected_cost_matches_monte_carlo():
    rng = np.random.default_rng(5)
    T, N = 15, 40000
    A, B = double_integrator()
    dynamics = make_dynamics(T, A, B, noise=1e-2, x0_var=0.1)
    controller = random_controller(rng, T, 2, 4)
    M = rng.normal(size=(T, 6, 6))
    C = M @ np.swapaxes(M, -1, -2) / 6
    cost = QuadraticCost(C=C, c=rng.normal(size=(T, 6)), const=rng.normal(size=T))
    X, U = simulate(dynamics, controller, N, rng)
    Z = np.concatenate([X, U], axis=-1)
    per_sample = (0.5 * np.einsum("nti,tij,ntj->nt", Z, C, Z) + np.einsum("nti,ti->nt", Z, cost.c)
                  + cost.const).sum(axis=1)
    marginals = forward_pass(DynamicsBatch.stack([dynamics]), ControllerBatch.stack([controller]))
    value = expected_cost(marginals, CostBatch.stack([cost]))[0]
    assert abs(per_sample.mean() - value) < 4 * per_sample.std() / np.sqrt(N)


# (f) ------------------------------------------------------------------------------------------
def test_nan_dynamics_raise_naming_the_condition():
    rng = np.random.default_rng(6)
    T = 20
    A, B = double_integrator()
    good, bad = make_dynamics(T, A, B), make_dynamics(T, A, B)
    bad.F[7, 1, 2] = np.nan
    cost = make_cost(T, [1, 1, 1, 1], [0.1, 0.1])
    reference = random_controller(rng, T, 2, 4)
    with pytest.raises(TrajOptError, match=r"condition 1 contain NaN"):
        KLConstrainedLQR().solve([good, bad], [cost, cost], [reference, reference], np.full(2, 5.0), np.ones(2))
    assert issubclass(TrajOptError, ValueError)
    bad_cost = make_cost(T, [1, 1, 1, 1], [0.1, 0.1])
    bad_cost.c[3, 0] = np.inf
    with pytest.raises(TrajOptError, match=r"cost of condition 0"):
        KLConstrainedLQR().solve([good], [bad_cost], [reference], np.full(1, 5.0), np.ones(1))


def indefinite_problem(T: int, action_weight: float):
    A, B = double_integrator()
    dynamics = make_dynamics(T, A, B)
    cost = make_cost(T, [1.0, 1.0, 0.1, 0.1], [action_weight, action_weight])
    reference = LinearGaussianController.from_covariance(np.zeros((T, 2, 4)), np.zeros((T, 2)),
                                                         np.broadcast_to(np.eye(2), (T, 2, 2)))
    return dynamics, cost, reference


def test_non_pd_q_uu_is_handled_by_raising_eta():
    T = 30
    dynamics, cost, reference = indefinite_problem(T, action_weight=-0.5)  # C_uu = −0.5 I: Q_uu needs η ≳ 0.5
    backward = kl_backward_pass(DynamicsBatch.stack([dynamics]), CostBatch.stack([cost]),
                                ControllerBatch.stack([reference]), np.array([1e-3]))
    assert backward.failed.tolist() == [True]
    result = KLConstrainedLQR().solve([dynamics], [cost], [reference], np.array([1e6]), np.array([1e-3]))
    assert result.eta[0] > 0.4 and result.backward_passes[0] >= 3
    assert all(np.all(np.linalg.eigvalsh(c.inv_cov) > 0) for c in result.controllers)


def test_batch_failure_is_reported_per_condition():
    T = 30
    good = indefinite_problem(T, action_weight=0.1)
    bad = indefinite_problem(T, action_weight=-0.5)
    backward = kl_backward_pass(DynamicsBatch.stack([good[0], bad[0], good[0]]),
                                CostBatch.stack([good[1], bad[1], good[1]]),
                                ControllerBatch.stack([good[2], bad[2], good[2]]), np.full(3, 1e-3))
    assert backward.failed.tolist() == [False, True, False]
    alone = kl_backward_pass(DynamicsBatch.stack([good[0]]), CostBatch.stack([good[1]]),
                             ControllerBatch.stack([good[2]]), np.full(1, 1e-3))
    np.testing.assert_allclose(backward.controller.K[0], alone.controller.K[0], rtol=1e-12)


def test_no_pd_solution_at_max_eta_keeps_the_reference_and_names_the_cost():
    T = 20
    dynamics, cost, reference = indefinite_problem(T, action_weight=-1.0)
    good = indefinite_problem(T, action_weight=0.1)
    solver = KLConstrainedLQR(max_eta=0.1)
    result = solver.solve([good[0], dynamics], [good[1], cost], [good[2], reference], np.array([10.0, 10.0]),
                          np.array([1e-4, 1e-4]))
    assert list(result.kept_reference) == [1]
    assert re.search(r"no positive-definite Q_uu even at η=0.1: the cost's Hessian in u", result.kept_reference[1])
    np.testing.assert_array_equal(result.controllers[1].K, reference.K)
    np.testing.assert_array_equal(result.controllers[1].cov, reference.cov)
    assert result.kl[1] == 0.0 and not result.converged[1]
    assert result.converged[0] and result.kl[0] > 0  # the other condition is solved as usual


def test_deviation_form_equals_the_kl_augmented_cost_in_original_coordinates():
    """Solving for δu = u − K̄x − k̄ is a change of variables: same K, k and Σ as the textbook form."""
    rng = np.random.default_rng(3)
    T, eta = 25, 0.7
    A, B = double_integrator()
    dynamics = make_dynamics(T, A + 0.02 * rng.normal(size=A.shape), B, drift=0.01 * rng.normal(size=4))
    cost = make_cost(T, [1.0, 2.0, 0.1, 0.3], [0.05, 0.02], target=rng.normal(size=4))
    reference = random_controller(rng, T, 2, 4)
    batches = DynamicsBatch.stack([dynamics]), CostBatch.stack([cost]), ControllerBatch.stack([reference])
    deviation = kl_backward_pass(*batches, np.array([eta])).controller
    textbook_cost = homogeneous_cost(batches[1].C, batches[1].c, 4) + eta * kl_cost(batches[2])
    textbook = lqr_backward(homogeneous_dynamics(batches[0]), textbook_cost).controller  # unnormalised: Σ/η
    np.testing.assert_allclose(deviation.K, textbook.K, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(deviation.k, textbook.k, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(deviation.cov, eta * textbook.cov, rtol=1e-9, atol=1e-12)


def test_huge_eta_on_unstable_fitted_dynamics_returns_the_reference():
    """The Berkeley failure mode: on a fitted model that grows ×1.3 per step, the textbook KL term's state
    part cancels the value function only approximately and Q_uu loses positive definiteness at
    η = 1e16. In deviation coordinates every η gives a PD Q_uu and η → ∞ returns the reference."""
    rng = np.random.default_rng(4)
    T = 100
    A, B = double_integrator()
    dynamics = make_dynamics(T, 1.3 * A, B)
    cost = make_cost(T, [1.0, 1.0, 0.1, 0.1], [1e-3, 1e-3])
    reference = random_controller(rng, T, 2, 4, gain=1.0)
    batches = DynamicsBatch.stack([dynamics]), CostBatch.stack([cost]), ControllerBatch.stack([reference])
    textbook_cost = homogeneous_cost(batches[1].C, batches[1].c, 4) + 1e16 * kl_cost(batches[2])
    assert lqr_backward(homogeneous_dynamics(batches[0]), textbook_cost).failed[0]  # the old formulation
    for eta in (1e4, 1e16, 1e40):
        assert not kl_backward_pass(*batches, np.array([eta])).failed[0]
    controller = kl_backward_pass(*batches, np.array([1e60])).controller
    np.testing.assert_allclose(controller.K[0], reference.K, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(controller.k[0], reference.k, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(controller.cov[0], reference.cov, rtol=1e-9)


def test_no_pd_solution_from_the_value_function_names_the_dynamics():
    """With C_uu and P̄ positive definite the only way to lose PD is through V (an indefinite state
    cost carried back through growing dynamics): the error says so instead of blaming C_uu."""
    T = 40
    A, B = double_integrator()
    dynamics = make_dynamics(T, 1.2 * A, B)
    cost = make_cost(T, [-5.0, -5.0, -1.0, -1.0], [1e-3, 1e-3])
    reference = LinearGaussianController.from_covariance(np.zeros((T, 2, 4)), np.zeros((T, 2)),
                                                         np.broadcast_to(np.eye(2), (T, 2, 2)))
    result = KLConstrainedLQR(max_eta=1.0).solve([dynamics], [cost], [reference], np.array([1e-3]),
                                                 np.array([1e-3]))
    assert "value function carried back through the fitted dynamics" in result.kept_reference[0]


# (g) ------------------------------------------------------------------------------------------
def test_batched_solve_equals_solving_each_condition_alone():
    rng = np.random.default_rng(7)
    T = 40
    A, B = double_integrator()
    problems = []
    for i in range(3):
        dynamics = make_dynamics(T, A + 0.01 * rng.normal(size=A.shape), B, x0=rng.normal(size=4))
        cost = make_cost(T, rng.uniform(0.5, 2, 4), rng.uniform(0.01, 0.1, 2), rng.normal(size=4))
        problems.append((dynamics, cost, random_controller(rng, T, 2, 4)))
    targets, eta_init = np.array([5.0, 20.0, 60.0]), np.array([1.0, 0.1, 10.0])
    solver = KLConstrainedLQR()
    together = solver.solve(*map(list, zip(*problems)), targets, eta_init)
    for i, (dynamics, cost, reference) in enumerate(problems):
        alone = solver.solve([dynamics], [cost], [reference], targets[i:i + 1], eta_init[i:i + 1])
        assert alone.eta[0] == pytest.approx(together.eta[i], rel=1e-12)
        assert alone.backward_passes[0] == together.backward_passes[i]
        np.testing.assert_allclose(together.controllers[i].K, alone.controllers[0].K, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(together.controllers[i].cov, alone.controllers[0].cov, rtol=1e-10)
        np.testing.assert_allclose(together.kl[i], alone.kl[0], rtol=1e-10)
    assert together.converged.all()
    assert together.batched_passes == together.backward_passes.max()


def test_solver_config_is_validated():
    with pytest.raises(ValueError, match="min_eta"):
        KLConstrainedLQR(min_eta=0.0)
    with pytest.raises(ConfigError, match="max_iterations"):
        KLConstrainedLQR(max_iterations=2.5)
    with pytest.raises(ValueError, match="kl_tolerance"):
        KLConstrainedLQR(kl_tolerance=1.5)


# (h) ------------------------------------------------------------------------------------------
def test_adapt_step_mult_examples():
    config = StepSizeConfig()
    previous = np.array([10.0, 10.0, 10.0, 10.0, 10.0])
    predicted = np.array([9.0, 9.0, 9.0, 9.0, 9.0])  # predicted improvement 1
    actual = np.array([9.5, 10.0, 11.0, 9.0, 9.0])    # actual improvement 0.5, 0, −1, 1, 1
    step = np.array([1.0, 1.0, 1.0, 1.0, 4.0])
    new = adapt_step_mult(step, previous, predicted, actual, config)
    # ratios 1/(2·0.5)=1, 1/(2·1)=0.5, 1/(2·2)=0.25, 1/(2·1e-4) → 5 (clip), then ×4 → 20 → 10 (max)
    np.testing.assert_allclose(new, [1.0, 0.5, 0.25, 5.0, 10.0])
    # Clipping at the bottom: a large deterioration shrinks by at most 10×, and never below min_step_mult.
    np.testing.assert_allclose(adapt_step_mult(np.array([1.0, 0.05]), np.array([10.0, 10.0]), np.array([9.9, 9.9]),
                                               np.array([100.0, 100.0]), config), [0.1, 0.01])
    assert kl_target(np.array([0.5, 2.0]), 100, StepSizeConfig(base_kl_step=0.2)).tolist() == [10.0, 40.0]
    with pytest.raises(ValueError):
        StepSizeConfig(min_step_mult=2.0, max_step_mult=1.0)


def test_a_step_is_rejected_only_when_its_samples_are_significantly_worse():
    config = StepSizeConfig(max_cost_increase=0.1, rejection_z=2.0)
    reference, reference_se = np.full(5, 10.0), np.full(5, 0.2)
    cost = np.array([10.5, 12.0, 12.0, 8.0, 20.0])
    se = np.array([0.2, 0.2, 1.5, 0.2, 0.2])
    # +5 % (under the 10 % bar); +20 % and significant; +20 % within the noise (2·hypot(1.5, 0.2) > 2); better; worse
    assert rejected_steps(cost, se, reference, reference_se, config).tolist() == [False, True, False, False, True]
    assert not rejected_steps(cost, se, None, None, config).any()
    negative = rejected_steps(np.array([-9.0]), np.array([0.01]), np.array([-10.0]), np.array([0.01]), config)
    assert negative.tolist() == [False]  # −10 → −9 is a 10 % increase of |cost|: not above the bar
    np.testing.assert_allclose(rejected_step_mult(np.array([10.0, 0.05]), config), [1.0, 0.01])


def test_overflowing_value_function_never_returns_nan():
    """Strongly unstable dynamics overflow the backward pass: an error or finite controllers, never NaN."""
    T = 400
    A = 3.0 * np.eye(4)
    B = np.vstack([np.zeros((2, 2)), 1e-3 * np.eye(2)])
    dynamics = make_dynamics(T, A, B)
    cost = make_cost(T, np.ones(4), 1e-2 * np.ones(2))
    reference = random_controller(np.random.default_rng(0), T, 2, 4)
    solver = KLConstrainedLQR(max_iterations=10)
    with np.errstate(all="raise"):  # the solver must not leak floating-point warnings either
        try:
            result = solver.solve([dynamics], [cost], [reference], np.array([10.0 * T]), np.array([1e-6]))
        except TrajOptError as error:
            assert "condition 0" in str(error)
            return
    controller = result.controllers[0]
    for array in (controller.K, controller.k, controller.cov):
        assert np.isfinite(array).all()


def test_traj_opt_rejects_a_step_whose_samples_got_worse_and_restarts_from_its_reference():
    """On the point mass: samples of the new controllers made much noisier than the controllers are cost
    more, so the step is rejected; the next C-step starts from the previous reference on its own model."""
    from gps.algorithms.traj_opt import TrajOpt
    from gps.noise import make_noise
    from hyperparams import point_mass

    task = point_mass.task.build()
    algorithm = TrajOpt(point_mass.algorithms["traj_opt"], task)
    agent = task.agent

    def sample(state, iteration, scale):
        return [agent.sample(controller, m, scale * make_noise(np.random.default_rng([iteration, m]),
                                                                   task.samples_per_condition, agent.T, agent.dU, 1.0))
                for m, controller in enumerate(algorithm.sampling_policies(state))]

    state0 = algorithm.initial_state()
    state1, report1 = algorithm.iterate(state0, sample(state0, 0, 1.0), 0, seed=0)
    assert report1.metrics["step_rejected"] == [False, False]
    state2, report2 = algorithm.iterate(state1, sample(state1, 1, 1.0), 1, seed=0)
    assert report2.metrics["step_rejected"] == [False, False]
    worse = sample(state2, 2, 1.0)
    worse[1] = agent.sample(state2.local.controllers[1], 1,
                            30.0 * make_noise(np.random.default_rng(9), 5, agent.T, agent.dU, 1.0))
    state3, report3 = algorithm.iterate(state2, worse, 2, seed=0)
    assert report3.metrics["step_rejected"] == [False, True]
    assert report3.sample_cost[1] > 2 * state2.reference_samples.cost[1]
    assert state3.local.last.reference[1] is state2.local.last.reference[1]  # the C-step restarted from p₁
    assert state3.local.last.dynamics[1] is state2.local.last.dynamics[1]
    assert state3.reference_samples.cost[1] == state2.reference_samples.cost[1]
    assert state3.local.last.reference[0] is state2.local.controllers[0]  # condition 0 went on as usual
    assert state3.local.step_mult[1] == pytest.approx(max(state2.local.step_mult[1] * 0.1, 0.01))
    # The rejection survives a checkpoint round trip.
    restored = algorithm.state_from_arrays(*algorithm.state_to_arrays(state3))
    np.testing.assert_array_equal(restored.reference_samples.cost, state3.reference_samples.cost)
    np.testing.assert_array_equal(restored.reference_samples.cost_se, state3.reference_samples.cost_se)


def test_a_condition_whose_step_collapsed_restarts_exploration_once():
    """On the point mass: a multiplier at its floor makes a condition sample its reference controller again
    with the initial exploration added, at the initial multiplier; the next iteration neither adapts nor
    judges that condition's (non-)step, and then it goes on as usual."""
    import dataclasses

    from gps.algorithms.initial import initial_controllers
    from gps.algorithms.traj_opt import TrajOpt
    from gps.noise import make_noise
    from hyperparams import point_mass

    task = point_mass.task.build()
    config = point_mass.algorithms["traj_opt"]
    algorithm = TrajOpt(config, task)
    agent = task.agent

    def sample(state, iteration):
        return [agent.sample(controller, m, make_noise(np.random.default_rng([iteration, m]),
                                                       task.samples_per_condition, agent.T, agent.dU, 1.0))
                for m, controller in enumerate(algorithm.sampling_policies(state))]

    state, _ = algorithm.iterate(algorithm.initial_state(), sample(algorithm.initial_state(), 0), 0, seed=0)
    state, _ = algorithm.iterate(state, sample(state, 1), 1, seed=0)
    local = config.local
    collapsed = dataclasses.replace(state, local=dataclasses.replace(
        state.local, step_mult=np.array([1.0, local.step_size.min_step_mult])))
    restarted, report = algorithm.iterate(collapsed, sample(collapsed, 2), 2, seed=0)
    assert report.metrics["exploration_restarted"] == [False, True]
    exploration = initial_controllers(local.initial_controller, task)[1].cov
    reference = restarted.local.last.reference[1]
    assert reference is collapsed.local.controllers[1]
    np.testing.assert_array_equal(restarted.local.controllers[1].K, reference.K)
    np.testing.assert_allclose(restarted.local.controllers[1].cov, reference.cov + exploration)
    assert restarted.local.step_mult[1] == local.initial_step_mult
    assert restarted.reference_samples.restarted.tolist() == [False, True]
    reloaded = algorithm.state_from_arrays(*algorithm.state_to_arrays(restarted))
    assert reloaded.reference_samples.restarted.tolist() == [False, True]
    after, report = algorithm.iterate(reloaded, sample(reloaded, 3), 3, seed=0)
    assert report.metrics["exploration_restarted"] == [False, False] and report.metrics["step_rejected"][1] is False
    assert report.metrics["step_mult"][1] == local.initial_step_mult  # not adapted after the restart
    assert after.reference_samples.restarted.tolist() == [False, False]
