"""PILQR: the model's per-sample cost prediction on a known linear system, the residual step split, the
PI² correction's bound, and PILQR and PILQR-MDGPS end to end on the point mass (learning, resume, bad
settings)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from gps.algorithms import build_algorithm
from gps.algorithms.pilqr import ResidualStepConfig, residual_correction, residual_step_mult
from gps.algorithms.pilqr_mdgps import PILQRMDGPSConfig
from gps.algorithms.traj_opt import ReferenceSamples
from gps.controllers.linear_gaussian import LinearGaussianController
from gps.costs.base import QuadraticCost
from gps.dynamics.linear_gaussian import LinearGaussianDynamics
from gps.noise import make_noise
from gps.samples import SampleBatch, StateLayout
from gps.traj_opt.path_integral import PathIntegralConfig, costs_to_go, weights_kl
from gps.traj_opt.predicted_costs import predicted_step_costs, residual_share
from gps.traj_opt.step_size import StepSizeConfig
from tests.run_records import point_mass_experiment, refused_point_mass_setting, run_experiment, straight_and_resumed

T, dX, dU, N = 12, 4, 2, 6


def linear_system(rng):
    """A random stable linear system, a controller, a quadratic cost and N samples drawn from them exactly."""
    A = np.eye(dX) + 0.05 * rng.standard_normal((dX, dX))
    B = 0.1 * rng.standard_normal((dX, dU))
    F = np.broadcast_to(np.concatenate([A, B], axis=1), (T, dX, dX + dU)).copy()
    f = np.broadcast_to(0.01 * rng.standard_normal(dX), (T, dX)).copy()
    dynamics = LinearGaussianDynamics(F=F, f=f, cov=np.broadcast_to(1e-6 * np.eye(dX), (T, dX, dX)).copy(),
                                      x0_mean=np.ones(dX), x0_cov=1e-4 * np.eye(dX))
    controller = LinearGaussianController.from_covariance(
        0.1 * rng.standard_normal((T, dU, dX)), 0.1 * rng.standard_normal((T, dU)),
        np.broadcast_to(0.2 * np.eye(dU), (T, dU, dU)).copy())
    M = rng.standard_normal((T, dX + dU, dX + dU))
    cost = QuadraticCost(C=np.einsum("tij,tkj->tik", M, M) + np.eye(dX + dU), c=rng.standard_normal((T, dX + dU)),
                         const=rng.uniform(0, 1, T))
    noise = rng.standard_normal((N, T, dU))
    X, U = np.empty((N, T, dX)), np.empty((N, T, dU))
    x = np.ones(dX) + 0.01 * rng.standard_normal((N, dX))
    for t in range(T):
        X[:, t] = x
        U[:, t] = controller.act(t, x, noise[:, t])
        x = np.concatenate([x, U[:, t]], axis=1) @ F[t].T + f[t]
    Z = np.concatenate([X, U], axis=-1)
    l = 0.5 * np.einsum("nti,tij,ntj->nt", Z, cost.C, Z) + np.einsum("nti,ti->nt", Z, cost.c) + cost.const
    layout = StateLayout((("x", dX),))
    return dynamics, controller, cost, SampleBatch(X=X, U=U, noise=noise, layout=layout), l


def test_the_exact_model_predicts_every_sample_cost_and_leaves_no_residual():
    dynamics, controller, cost, batch, l = linear_system(np.random.default_rng(0))
    predicted = predicted_step_costs(dynamics, controller, cost, batch.X[:, 0], batch.noise)
    np.testing.assert_allclose(predicted, l, rtol=1e-10, atol=1e-10)
    assert residual_share(l, l - predicted) < 1e-10


def test_a_wrong_model_leaves_a_residual_in_proportion_to_its_error():
    dynamics, controller, cost, batch, l = linear_system(np.random.default_rng(1))
    shares = []
    for error in (0.01, 0.1):
        F = dynamics.F.copy()
        F[:, :, dX:] *= 1.0 + error  # the actions' effect mis-scaled
        wrong = LinearGaussianDynamics(F=F, f=dynamics.f, cov=dynamics.cov, x0_mean=dynamics.x0_mean,
                                       x0_cov=dynamics.x0_cov)
        predicted = predicted_step_costs(wrong, controller, cost, batch.X[:, 0], batch.noise)
        shares.append(residual_share(l, l - predicted))
    assert 0 < shares[0] < shares[1]
    assert shares[1] == pytest.approx(10 * shares[0], rel=0.2)  # first order in the model's error


def test_the_residual_share_sets_the_lqr_step():
    bounds = StepSizeConfig(min_step_mult=0.1, max_step_mult=4.0)
    config = ResidualStepConfig(decrease_above=0.2, increase_below=0.05, factor=2.0)
    shares = np.array([0.5, 0.1, 0.01, 0.5, 0.01])
    step = residual_step_mult(np.array([1.0, 1.0, 1.0, 0.15, 3.0]), shares, config, bounds)
    np.testing.assert_allclose(step, [0.5, 1.0, 2.0, 0.1, 4.0])
    constant = residual_step_mult(np.ones(5), shares, ResidualStepConfig(rule="constant"), bounds)
    np.testing.assert_array_equal(constant, 1.0)


def test_the_correction_keeps_k_where_the_model_explains_everything_and_its_weights_within_the_bound():
    rng = np.random.default_rng(2)
    dynamics, controller, cost, batch, l = linear_system(rng)
    config = PathIntegralConfig(kl_bound=0.5, covariance_damping=2.0)
    # No residual: every sample weighs the same and the (centred) correction leaves k where LQR put it;
    # the reference's uncentred estimate moves it by the samples' mean noise.
    (corrected,), (result,) = residual_correction([controller], [batch], [l], [np.zeros_like(l)], config)
    np.testing.assert_array_equal(corrected.K, controller.K)
    np.testing.assert_allclose(corrected.k, controller.k, atol=1e-12)
    uncentred = PathIntegralConfig(kl_bound=0.5, centred=False)
    (corrected,), _ = residual_correction([controller], [batch], [l], [np.zeros_like(l)], uncentred)
    mean_noise = np.einsum("tij,tj->ti", controller.chol, batch.noise.mean(axis=0))
    np.testing.assert_allclose(corrected.k, controller.k + mean_noise, atol=1e-12)
    # A residual far more varied than the cost itself: the residual's own temperature holds the bound.
    residual = 100.0 * rng.standard_normal(l.shape)
    (_,), (result,) = residual_correction([controller], [batch], [l], [residual], config)
    assert (weights_kl(result.weights) <= 0.5 + 1e-9).all()
    np.testing.assert_allclose(result.weight_kl.max(), 0.5, atol=1e-6)
    (_,), (result,) = residual_correction([controller], [batch], [l], [residual], config, kl_bounds=[0.2])
    np.testing.assert_allclose(result.weight_kl.max(), 0.2, atol=1e-6)
    assert costs_to_go(residual).shape == (N, T)


@pytest.mark.parametrize("make, message", [
    (lambda: ResidualStepConfig(decrease_above=0.05, increase_below=0.2), "need 0 ≤ increase_below ≤ decrease_above"),
    (lambda: ResidualStepConfig(rule="ratio"), r"rule must be one of \['residual', 'constant'\]"),
    (lambda: ResidualStepConfig(factor=1.0), "factor must be > 1"),
    (lambda: PILQRMDGPSConfig(sample_on_policy=True), "sample_on_policy must be false"),
    (lambda: PILQRMDGPSConfig(step_rule="shared"), r"step_rule must be one of \['policy', 'residual'\]"),
    (lambda: PILQRMDGPSConfig(pi2_follows_step=1), "pi2_follows_step: expected true or false"),
])
def test_bad_pilqr_settings_are_refused(make, message):
    with pytest.raises((ValueError, TypeError), match=message):
        make()


# -- end to end on the point mass ------------------------------------------------------------------------------


def test_pilqr_solves_the_known_linear_system(tmp_path):
    exp = point_mass_experiment(tmp_path, "pilqr", 4)
    run_dir = tmp_path / "run"
    history = run_experiment(exp, run_dir)
    first, last = history[0], history[-1]
    assert np.mean(last["cost"]) < 0.05 * np.mean(first["cost"])
    assert max(last["final_distance"]) < 0.05
    # The model of a linear system is right: the residual is a small share, and the LQR's step grows.
    assert max(max(r["residual_share"]) for r in history) < 0.2
    assert all(m > 1.0 for m in last["step_mult"])
    assert all(total > 0 for total in last["kl_total"])


@pytest.mark.parametrize("step_rule", ["policy", "residual"])
def test_pilqr_mdgps_steps_by_the_policy_or_by_the_residual(step_rule):
    """Under the policy rule the multipliers are MDGPS's shared ones, from the linearised policy's
    predicted and actual improvement (equal over conditions), and the PI² step's bound is scaled by
    a multiplier below 1; under the residual rule each multiplier follows its own condition's
    residual share."""
    from hyperparams import point_mass

    config = point_mass.algorithms["pilqr_mdgps"]
    config = dataclasses.replace(config, step_rule=step_rule,
                                 local=dataclasses.replace(config.local, initial_step_mult=0.25))
    task = point_mass.task.build()
    algorithm = build_algorithm("pilqr_mdgps", config, task)
    shared, rule = [], algorithm.shared_step_mult

    def recorded_shared_rule(*args):  # MDGPS's rule, recording what it returned
        shared.append(rule(*args))
        return shared[-1]

    algorithm.shared_step_mult = recorded_shared_rule
    state = algorithm.initial_state()
    for iteration in range(3):
        before = state.local.step_mult
        samples = point_mass_samples(task, algorithm.sampling_policies(state), iteration)
        state, report = algorithm.iterate(state, samples, iteration, seed=0)
        if iteration == 0 and step_rule == "policy":  # the first C-step takes the initial multiplier
            assert max(report.metrics["pi2_weight_kl"]) <= 0.25 * config.pi2.kl_bound + 1e-9
    if step_rule == "policy":
        assert len(shared) == 2 and np.ptp(report.metrics["step_mult"]) == 0
        np.testing.assert_array_equal(report.metrics["step_mult"], shared[-1])
    else:
        assert not shared
        shares = np.asarray(report.metrics["residual_share"])
        np.testing.assert_array_equal(report.metrics["step_mult"],
                                      residual_step_mult(before, shares, config.step, config.local.step_size))


def test_pilqr_mdgps_pi2_keeps_its_bound_when_told_not_to_follow_the_step():
    """At a multiplier of 0.25 the PI² temperatures are higher (the weights flatter) when its bound
    follows the step than with ``pi2_follows_step`` off, on the same samples."""
    from hyperparams import point_mass

    config = point_mass.algorithms["pilqr_mdgps"]
    config = dataclasses.replace(config, local=dataclasses.replace(config.local, initial_step_mult=0.25))
    task = point_mass.task.build()
    temperatures = {}
    for follows in (True, False):
        algorithm = build_algorithm("pilqr_mdgps", dataclasses.replace(config, pi2_follows_step=follows), task)
        state = algorithm.initial_state()
        _, report = algorithm.iterate(state, point_mass_samples(task, algorithm.sampling_policies(state), 0), 0, seed=0)
        temperatures[follows] = np.asarray(report.metrics["pi2_temperature"])
    assert (temperatures[True] > temperatures[False]).all()


def point_mass_samples(task, policies, iteration: int):
    agent = task.agent
    return [agent.sample(policy, m, make_noise(np.random.default_rng([iteration, m]), task.samples_per_condition,
                                               agent.T, agent.dU, 1.0))
            for m, policy in enumerate(policies)]


@pytest.mark.parametrize("reject", [True, False])
def test_a_step_whose_samples_got_worse_goes_back_to_its_reference(reject):
    """Reference samples that cost nothing make every new sample significantly worse: with
    ``reject_worse_steps`` each condition goes back to the controller the step started from, at the
    rejected multiplier, and its next samples (of that controller again) are not judged."""
    from hyperparams import point_mass

    config = dataclasses.replace(point_mass.algorithms["pilqr"], reject_worse_steps=reject)
    task = point_mass.task.build()
    algorithm = build_algorithm("pilqr", config, task)
    first = algorithm.initial_state()
    state, _ = algorithm.iterate(first, point_mass_samples(task, algorithm.sampling_policies(first), 0), 0, seed=0)
    M = task.agent.n_conditions
    assert state.reference_samples is not None and not state.reference_samples.restarted.any()
    flattering = dataclasses.replace(state, reference_samples=ReferenceSamples(
        cost=np.zeros(M), cost_se=np.zeros(M), restarted=np.zeros(M, dtype=bool)))
    after, report = algorithm.iterate(flattering, point_mass_samples(task, algorithm.sampling_policies(state), 1), 1,
                                      seed=0)
    assert report.metrics["step_rejected"] == [reject] * M
    if not reject:
        return
    for back, started_from in zip(after.local.controllers, state.local.last.reference):
        np.testing.assert_array_equal(back.K, started_from.K)
        np.testing.assert_array_equal(back.k, started_from.k)
        np.testing.assert_array_equal(back.cov, started_from.cov)
    np.testing.assert_allclose(after.local.step_mult, np.clip(state.local.step_mult * config.local.step_size.min_ratio,
                                                              config.local.step_size.min_step_mult, None))
    np.testing.assert_array_equal(after.local.eta, state.local.eta)
    assert after.reference_samples.restarted.all()
    np.testing.assert_array_equal(after.reference_samples.cost, np.zeros(M))
    # The next iteration samples those controllers again and judges nothing.
    _, report = algorithm.iterate(after, point_mass_samples(task, algorithm.sampling_policies(after), 2), 2, seed=0)
    assert report.metrics["step_rejected"] == [False] * M


@pytest.mark.parametrize("algorithm", ["pilqr", "pilqr_mdgps"])
def test_an_interrupted_pilqr_run_resumes_bit_identically(tmp_path, algorithm):
    _, _, history = straight_and_resumed(tmp_path, point_mass_experiment(tmp_path, algorithm, 3), 3)
    assert {"residual_share", "kl_total", "pi2_weight_kl"} <= set(history[-1])


@pytest.mark.parametrize("algorithm, override, message", [
    ("pilqr", "algorithm.step.decrease_above=0.01", "need 0 ≤ increase_below ≤ decrease_above"),
    ("pilqr", "algorithm.pi2.covariance_mixing=0", "covariance_mixing must be in (0, 1]"),
    ("pilqr", 'algorithm.reject_worse_steps="yes"', "reject_worse_steps"),
    ("pilqr_mdgps", "algorithm.sample_on_policy=true", "sample_on_policy must be false"),
])
def test_a_bad_pilqr_setting_is_one_line(tmp_path, capsys, algorithm, override, message):
    assert message in refused_point_mass_setting(tmp_path, capsys, algorithm, override)


def test_the_policy_push_task_adds_held_out_free_pushes():
    """push_block_mdgps trains on push_block's 4 pushes and 12 more, none within 4 cm of a held-out start,
    each from its own arm start and from that start perturbed."""
    import hyperparams.push_block_mdgps as push_mdgps
    from agents.panda.push_conditions import TEST_PUSHES, TRAINING_PUSHES

    conditions = push_mdgps.task.agent.conditions
    assert len(conditions) == 32 and len(push_mdgps.task.test_conditions) == len(TEST_PUSHES)
    assert push_mdgps.PUSHES[:4] == TRAINING_PUSHES and len(push_mdgps.PUSHES) == 16
    starts = np.array([b for b, _ in push_mdgps.PUSHES])
    held_out = np.array([b for b, _ in TEST_PUSHES])
    assert np.linalg.norm(starts[4:, None] - held_out[None], axis=-1).min() >= 0.04
    assert all(0.10 <= np.linalg.norm(np.subtract(g, b)) <= 0.13 for b, g in push_mdgps.PUSHES[4:])
    for nominal, perturbed in zip(conditions[::2], conditions[1::2]):  # the same push, another arm start
        assert dataclasses.replace(perturbed, initial_qpos=nominal.initial_qpos) == nominal
        offset = np.subtract(perturbed.initial_qpos, nominal.initial_qpos)
        assert 0 < np.abs(offset).max() < 5 * push_mdgps.START_NOISE
    assert set(push_mdgps.algorithms) == {"pilqr_mdgps", "mdgps", "pilqr", "traj_opt"}
