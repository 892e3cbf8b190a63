"""The fitted-model check and the ridge fallback of the dynamics fitter."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from gps.algorithms.local_controllers import DynamicsFitter
from gps.controllers.linear_gaussian import LinearGaussianController
from gps.dynamics.fit import fit_joint
from gps.dynamics.niw import NormalInverseWishart
from gps.dynamics.prior import DynamicsPrior, DynamicsPriorConfig
from gps.samples import SampleBatch, StateLayout
from gps.traj_opt.model_check import model_spread_ratio
from tests.test_traj_opt import double_integrator, make_dynamics, random_controller, simulate

T, N = 60, 5


def test_the_true_model_explains_its_samples_and_an_unstable_one_does_not():
    rng = np.random.default_rng(0)
    A, B = double_integrator()
    dynamics = make_dynamics(T, A, B, noise=1e-4)
    controller = random_controller(rng, T, 2, 4, gain=0.5, var=0.5)
    X, _ = simulate(dynamics, controller, 20, rng)
    assert 0.5 < model_spread_ratio(dynamics, controller, X) < 2.0
    assert model_spread_ratio(make_dynamics(T, 1.3 * A, B, noise=1e-4), controller, X) > 1e3
    assert np.isnan(model_spread_ratio(dynamics, controller, X[:1]))  # one sample shows no spread


class RedundantStatePrior:
    """A dynamics prior for x = [p (2), v (2), y (2)] with y ≡ p, as end-effector points are functions of
    the joint angles: its pseudo-data barely vary along y − p (variance 1e-7) but tie x'_y to y − p with
    gain 3. No sample can contradict that (they never leave y = p), yet the closed loop of any model that
    keeps it grows ×2 per step off the manifold. Only the ridge removes it."""

    def __init__(self, A: np.ndarray, B: np.ndarray, strength: float = 5.0) -> None:
        dX, dU = 6, 2
        gain = np.zeros((dX, dX + dU))
        embed = np.zeros((dX, 4))
        embed[:4, :4] = np.eye(4)
        embed[4:, :2] = np.eye(2)
        gain[:, :4] = embed @ A  # x' of the true system, with y' = p'
        gain[:, dX:] = embed @ B
        off = np.zeros(dX + dU)
        off[[0, 4]] = [-1 / np.sqrt(2), 1 / np.sqrt(2)]  # the direction y − p of the first coordinate
        gain[4] += 3.0 * np.sqrt(2) * off
        on = np.eye(dX + dU)[:, [0, 1, 2, 3, 6, 7]]
        on[4, 0] = on[5, 1] = 1.0  # the manifold: moving p moves y
        cov_inputs = 0.1 * on @ on.T + 1e-7 * np.outer(off, off) + 1e-12 * np.eye(dX + dU)
        joint = np.block([[cov_inputs, cov_inputs @ gain.T],
                          [gain @ cov_inputs, gain @ cov_inputs @ gain.T + 1e-6 * np.eye(dX)]])
        self.niw = NormalInverseWishart(mean=np.zeros((T - 1, 2 * dX + dU)),
                                        scatter=np.broadcast_to(strength * joint, (T - 1,) + joint.shape),
                                        mean_count=np.full(T - 1, strength), scatter_count=np.full(T - 1, strength))

    def update(self, X, U, seed):
        return self

    def evaluate(self, X, U) -> NormalInverseWishart:
        return self.niw


def redundant_samples(rng):
    A, B = double_integrator()
    controller = random_controller(rng, T, 2, 4, gain=0.5, var=0.5)
    X, U = simulate(make_dynamics(T, A, B, noise=1e-4), controller, N, rng)
    X = np.concatenate([X, X[..., :2]], axis=-1)
    K = np.concatenate([controller.K, np.zeros((T, 2, 2))], axis=-1)
    sampled = LinearGaussianController.from_covariance(K, controller.k, controller.cov)
    layout = StateLayout((("p", 2), ("v", 2), ("y", 2)))
    return SampleBatch(X=X, U=U, noise=np.zeros_like(U), layout=layout), sampled, (A, B)


def test_the_fitter_strengthens_the_ridge_until_the_model_explains_its_samples():
    batch, sampled, (A, B) = redundant_samples(np.random.default_rng(1))
    prior = RedundantStatePrior(A, B)
    config = DynamicsPriorConfig(regularization=1e-9, max_regularization=1e-2)
    assert model_spread_ratio(fit_joint(batch.X, batch.U, prior).dynamics(1e-9), sampled, batch.X) > 1e3
    fit = DynamicsFitter(config, per_condition=True).fit((prior,), [batch], seed=0, iteration=0,
                                                         controllers=[sampled])
    assert fit.spread_ratio[0] <= config.max_model_spread
    assert config.regularization < fit.regularization[0] <= config.max_regularization
    weaker = fit_joint(batch.X, batch.U, prior).dynamics(fit.regularization[0] / 10)
    assert model_spread_ratio(weaker, sampled, batch.X) > config.max_model_spread  # the first level that passes
    assert fit.warnings == ()
    unchecked = DynamicsFitter(config, per_condition=True).fit((prior,), [batch], 0, 0)
    assert unchecked.regularization[0] == config.regularization and np.isnan(unchecked.spread_ratio[0])


def test_a_model_no_ridge_can_fix_is_kept_at_its_best_with_a_warning():
    batch, sampled, (A, B) = redundant_samples(np.random.default_rng(2))
    config = DynamicsPriorConfig(regularization=1e-9, max_regularization=1e-8)
    fit = DynamicsFitter(config, per_condition=True).fit((RedundantStatePrior(A, B),), [batch], 0, 0,
                                                         controllers=[sampled])
    assert fit.spread_ratio[0] > config.max_model_spread
    assert len(fit.warnings) == 1 and "condition 0" in fit.warnings[0]
    assert "under the controller that drew them" in fit.warnings[0]


@pytest.mark.parametrize("field,value", [("max_model_spread", 1.0), ("max_model_spread", float("inf")),
                                         ("max_regularization", 0.0), ("max_regularization", 1e-9)])
def test_model_check_settings_are_validated(field, value):
    with pytest.raises(ValueError, match=field):
        DynamicsPriorConfig(**{field: value})


def test_the_fitter_also_checks_each_model_under_the_c_steps_reference():
    """MDGPS's C-step works under the linearised policy, not under the controller that drew the
    samples: a model that explains the samples may still diverge along the states the reference leads
    it to, and is refitted with a stronger ridge until it does not."""
    rng = np.random.default_rng(0)
    A, B = double_integrator()
    sampled = random_controller(rng, T, 2, 4, gain=0.5, var=0.5)
    X, U = simulate(make_dynamics(T, A, B, noise=1e-4), sampled, N, rng)
    batch = SampleBatch(X=X, U=U, noise=np.zeros_like(U), layout=StateLayout((("p", 2), ("v", 2))))
    reference = LinearGaussianController.from_covariance(sampled.K + rng.normal(0.0, 2.0, sampled.K.shape),
                                                         sampled.k, sampled.cov)
    config = DynamicsPriorConfig(prior="none", regularization=1e-6, max_regularization=1e-1, check_under_reference=True)
    prior = DynamicsPrior(config)
    joint = fit_joint(X, U, prior.update(X, U, seed=0))
    weakest = joint.dynamics(config.regularization)
    assert model_spread_ratio(weakest, sampled, X) <= config.max_model_spread
    assert model_spread_ratio(weakest, reference, X) > config.max_model_spread
    fitter = DynamicsFitter(config, per_condition=True)

    sampled_only = fitter.fit((prior,), [batch], seed=0, iteration=0, controllers=[sampled])
    assert sampled_only.regularization[0] == config.regularization

    both = fitter.fit((prior,), [batch], seed=0, iteration=0, controllers=[sampled], references=[reference])
    ridge = both.regularization[0]
    assert config.regularization < ridge <= config.max_regularization and both.warnings == ()
    model = both.dynamics[0]
    assert both.spread_ratio[0] == pytest.approx(max(model_spread_ratio(model, c, X) for c in (sampled, reference)))
    assert both.spread_ratio[0] <= config.max_model_spread
    weaker = joint.dynamics(ridge / 10)
    assert model_spread_ratio(weaker, reference, X) > config.max_model_spread  # the first level that passes
    # Samples of a global policy (no sampled controllers) are still checked under the reference.
    reference_only = fitter.fit((prior,), [batch], seed=0, iteration=0, references=[reference])
    assert reference_only.regularization[0] == ridge
    # Off (the default), the reference is not checked.
    off = DynamicsFitter(dataclasses.replace(config, check_under_reference=False), per_condition=True)
    unchecked = off.fit((prior,), [batch], seed=0, iteration=0, controllers=[sampled], references=[reference])
    assert unchecked.regularization[0] == config.regularization
    # No ridge up to this one explains the reference's states: the best model, and a warning naming the check.
    capped = DynamicsFitter(dataclasses.replace(config, max_regularization=1e-4), per_condition=True)
    fit = capped.fit((prior,), [batch], seed=0, iteration=0, controllers=[sampled], references=[reference])
    assert len(fit.warnings) == 1 and "under the C-step's reference" in fit.warnings[0]
