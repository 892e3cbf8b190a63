"""The physics dynamics prior: the MuJoCo agent's linearised control step, the NIW prior built from it, and its
selection in the config."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from agents.linear_system import PointMassAgent, PointMassConfig
from gps.algorithms.local_controllers import DynamicsFitter, LocalControllerConfig, LocalControllers
from gps.config import apply_override, parse_assignment
from gps.controllers import LinearGaussianController
from gps.dynamics.fit import fit_dynamics, fit_joint
from gps.dynamics.niw import NormalInverseWishart
from gps.dynamics.physics_prior import PhysicsLinearisation, physics_niw_prior, pooled_niw
from gps.dynamics.prior import DynamicsPrior, DynamicsPriorConfig, transition_tuples
from gps.errors import UserError
from gps.task import LinearisesDynamics
from tests.run_records import experiment_folder


def open_loop(T: int, dU: int, dX: int, k: np.ndarray) -> LinearGaussianController:
    return LinearGaussianController.from_covariance(np.zeros((T, dU, dX)), k, np.tile(np.eye(dU), (T, 1, 1)))


# -- the MuJoCo agent's linearisation -------------------------------------------------------------------------


@pytest.fixture(scope="module")
def reach():
    """arm_reach's task over 8 steps; condition 1 repeats condition 0 from joint angles 1e-4 rad off."""
    from hyperparams import arm_reach

    config = dataclasses.replace(arm_reach.task, agent=dataclasses.replace(arm_reach.task.agent, T=8))
    return config.build(episodes=2, seed=3, initial_joint_noise=1e-4)


def test_the_linearisation_matches_the_agents_own_rollouts(reach):
    """F, f reproduce the rollout at its expansion points, and predict to first order how a rollout
    from a perturbed start (joint angles, then velocities too) and one with a perturbed action differ."""
    agent = reach.agent
    assert isinstance(agent, LinearisesDynamics)
    T, dU, dX = agent.T, agent.dU, agent.dX
    k = np.random.default_rng(0).normal(0.0, 5.0, (T, dU))
    nominal = agent.sample(open_loop(T, dU, dX, k), 0, np.zeros((1, T, dU)))
    X, U = nominal.X[0], nominal.U[0]
    F, f = agent.linearise_dynamics(X, U, 0)
    assert F.shape == (T, dX, dX + dU) and f.shape == (T, dX)
    assert not F[-1].any() and not f[-1].any()
    Z = np.concatenate([X, U], axis=1)
    np.testing.assert_allclose(np.einsum("tij,tj->ti", F[:-1], Z[:-1]) + f[:-1], X[1:], rtol=0, atol=1e-10)

    # A rollout from perturbed joint angles (the second condition), the same actions: at t = 0 only
    # the angles differ, later the velocities too.
    perturbed = agent.sample(open_loop(T, dU, dX, k), 1, np.zeros((1, T, dU)))
    np.testing.assert_array_equal(perturbed.U[0], U)
    for t in range(3):
        dx = perturbed.X[0, t] - X[t]
        change = perturbed.X[0, t + 1] - X[t + 1]
        predicted = F[t, :, :dX] @ dx
        assert np.abs(predicted - change).max() < 1e-2 * np.abs(change).max()
    # A perturbed action at step 2.
    du = np.random.default_rng(1).normal(0.0, 1e-3, dU)
    k_pushed = k.copy()
    k_pushed[2] += du
    pushed = agent.sample(open_loop(T, dU, dX, k_pushed), 0, np.zeros((1, T, dU)))
    change = pushed.X[0, 3] - X[3]
    assert np.abs(F[2, :, dX:] @ du - change).max() < 1e-2 * np.abs(change).max()
    # The map depends on x through its joint slices only.
    joints = np.r_[np.arange(agent.layout["joint_pos"].start, agent.layout["joint_pos"].stop),
                   np.arange(agent.layout["joint_vel"].start, agent.layout["joint_vel"].stop)]
    derived = np.setdiff1d(np.arange(dX), joints)
    assert not F[:, :, derived].any()


def test_the_linearisation_leaves_rollouts_untouched(reach):
    agent = reach.agent
    T, dU, dX = agent.T, agent.dU, agent.dX
    k = np.full((T, dU), 2.0)
    before = agent.sample(open_loop(T, dU, dX, k), 0, np.zeros((1, T, dU)))
    agent.linearise_dynamics(before.X[0], before.U[0], 1)
    after = agent.sample(open_loop(T, dU, dX, k), 0, np.zeros((1, T, dU)))
    np.testing.assert_array_equal(after.X, before.X)
    with pytest.raises(ValueError, match="X and U"):
        agent.linearise_dynamics(before.X[0, :, :5], before.U[0], 0)
    with pytest.raises(IndexError):
        agent.linearise_dynamics(before.X[0], before.U[0], 9)


# -- the prior ------------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def point_mass_samples():
    """Two noisy open-loop rollouts of the exact linear point mass: too few to regress dX + dU = 6 inputs."""
    agent = PointMassAgent(PointMassConfig(dim=2, T=20))
    rng = np.random.default_rng(0)
    noise = rng.standard_normal((2, agent.T, agent.dU))
    controller = LinearGaussianController.from_covariance(np.zeros((agent.T, agent.dU, 4)),
                                                          np.zeros((agent.T, agent.dU)),
                                                          np.tile(np.eye(agent.dU), (agent.T, 1, 1)))
    return agent, agent.sample(controller, 0, noise)


@pytest.mark.parametrize("kind", ["physics", "gmm+physics"])
def test_the_physics_prior_recovers_a_known_linear_system_from_two_samples(point_mass_samples, kind):
    agent, batch = point_mass_samples
    exact = np.hstack([agent.A, agent.B])
    config = DynamicsPriorConfig(prior=kind, max_clusters=2, min_points_per_cluster=10)
    prior = DynamicsPrior(config).update(batch.X, batch.U, seed=0)
    physics = PhysicsLinearisation(*agent.linearise_dynamics(batch.X.mean(axis=0), batch.U.mean(axis=0), 0))
    model = fit_dynamics(batch.X, batch.U, prior, regularization=1e-12, physics=physics)
    # (the mixture's covariance floor keeps the GMM prior a few 1e-5 off an exact linear model)
    np.testing.assert_allclose(model.F[:-1], np.broadcast_to(exact, model.F[:-1].shape), atol=1e-4)
    np.testing.assert_allclose(model.f[:-1], 0.0, atol=1e-4)
    # Plain regression on the same two samples cannot tell the columns apart.
    plain = fit_dynamics(batch.X, batch.U, DynamicsPrior(DynamicsPriorConfig(prior="none")), regularization=1e-9)
    assert np.abs(plain.F[:-1] - exact).max() > 0.1


def test_the_physics_prior_conditions_to_its_linearisation(point_mass_samples):
    """Its joint Gaussian's conditional is F exactly, its mean that of the samples' inputs; it counts as
    ``strength`` pseudo-observations, and the data win where they speak against it."""
    agent, batch = point_mass_samples
    T, dX, dU = agent.T, 4, agent.dU
    F = np.zeros((T, dX, dX + dU))
    F[:-1] = np.hstack([agent.A, agent.B]) + 0.05  # a model somewhat off
    tuples = transition_tuples(batch.X, batch.U)
    niw = physics_niw_prior(PhysicsLinearisation(F, np.zeros((T, dX))), tuples, strength=3.0)
    np.testing.assert_array_equal(niw.mean_count, 3.0)
    np.testing.assert_array_equal(niw.scatter_count, 3.0)
    np.testing.assert_allclose(niw.mean[:, :dX + dU], tuples[:, :, :dX + dU].mean(axis=1))
    cov = niw.scatter / 3.0
    gain = np.linalg.solve(cov[:, :dX + dU, :dX + dU], cov[:, :dX + dU, dX + dU:]).swapaxes(1, 2)
    np.testing.assert_allclose(gain, F[:-1], atol=1e-8)
    assert np.all(np.linalg.eigvalsh(cov) > 0)
    # With many samples the fit leaves the wrong model for the data's, once they spread (their states
    # start together: in the first steps the prior speaks for the directions they hardly explore).
    rng = np.random.default_rng(1)
    many = agent.sample(open_loop(T, dU, dX, np.zeros((T, dU))), 0, rng.standard_normal((200, T, dU)))
    prior = DynamicsPrior(DynamicsPriorConfig(prior="physics"))
    fitted = fit_dynamics(many.X, many.U, prior, regularization=1e-9,
                          physics=PhysicsLinearisation(F, np.zeros((T, dX))))
    exact = np.hstack([agent.A, agent.B])
    assert np.abs(fitted.F[10:-1] - exact).max() < 0.1 * np.abs(F[10:-1] - exact).max()


def test_pooling_two_priors_adds_their_pseudo_observations():
    rng = np.random.default_rng(2)
    T, d = 3, 4
    first = NormalInverseWishart(mean=rng.normal(size=(T, d)), scatter=np.tile(2.0 * np.eye(d), (T, 1, 1)),
                                 mean_count=np.full(T, 1.0), scatter_count=np.full(T, 0.5))
    second = NormalInverseWishart(mean=rng.normal(size=(T, d)), scatter=np.tile(np.eye(d), (T, 1, 1)),
                                  mean_count=np.full(T, 3.0), scatter_count=np.full(T, 3.0))
    pooled = pooled_niw(first, second)
    np.testing.assert_allclose(pooled.mean, (first.mean + 3.0 * second.mean) / 4.0)
    shift = first.mean - second.mean
    np.testing.assert_allclose(pooled.scatter, 3.0 * np.eye(d) + 0.75 * shift[:, :, None] * shift[:, None, :])
    np.testing.assert_array_equal(pooled.mean_count, 4.0)
    np.testing.assert_array_equal(pooled.scatter_count, 3.5)
    empty = NormalInverseWishart.uninformative(T, d)
    same = pooled_niw(empty, second)
    for got, want in zip(same, second):
        np.testing.assert_allclose(got, want)


# -- the config -------------------------------------------------------------------------------------------------


def test_the_prior_is_selected_in_the_config():
    config = LocalControllerConfig()
    assert config.dynamics.prior == "gmm" and not config.dynamics.uses_physics
    for text in ("physics", "gmm+physics", "gmm", "none"):
        key, value = parse_assignment(f"dynamics.prior={text}")
        chosen = apply_override(config, key, value)
        assert chosen.dynamics.prior == text
        assert chosen.dynamics.uses_physics == ("physics" in text)
        assert chosen.dynamics.uses_mixture == text.startswith("gmm")
    assert apply_override(config, "dynamics.physics_strength", 10.0).dynamics.physics_strength == 10.0


@pytest.mark.parametrize("bad, message", [
    ({"prior": "mujoco"}, "'gmm', 'none', 'physics', 'gmm\\+physics'"), ({"physics_strength": 0.0}, "physics_strength"),
    ({"physics_strength": -1.0}, "physics_strength"), ({"physics_strength": math.nan}, "physics_strength"),
    ({"physics_strength": "1"}, "physics_strength"),
])
def test_bad_prior_settings_are_refused(bad, message):
    with pytest.raises(ValueError, match=message):
        DynamicsPriorConfig(**bad)


class _Unlinearisable:
    """The point mass as an agent that does not offer its linearisation (only the Agent protocol)."""

    def __init__(self, agent: PointMassAgent) -> None:
        self._agent = agent
        self.layout, self.dU, self.T, self.dt, self.n_conditions = (agent.layout, agent.dU, agent.T, agent.dt,
                                                                    agent.n_conditions)

    def sample(self, policy, condition, noise):
        return self._agent.sample(policy, condition, noise)


def test_a_physics_prior_needs_an_agent_that_linearises(point_mass_samples):
    from hyperparams import point_mass

    task = point_mass.task.build()
    physics = apply_override(point_mass.algorithms["traj_opt"].local, "dynamics.prior", "physics")
    LocalControllers(physics, task)  # the point mass linearises exactly
    task.agent = _Unlinearisable(task.agent)
    assert not isinstance(task.agent, LinearisesDynamics)
    with pytest.raises(UserError, match="LinearisesDynamics"):
        LocalControllers(physics, task)
    LocalControllers(point_mass.algorithms["traj_opt"].local, task)  # the GMM prior does not need it
    with pytest.raises(ValueError, match="linearised dynamics"):
        DynamicsFitter(physics.dynamics, per_condition=True)
    _, batch = point_mass_samples
    with pytest.raises(ValueError, match="linearised dynamics"):
        fit_joint(batch.X, batch.U, DynamicsPrior(physics.dynamics))
    with pytest.raises(ValueError, match="linearisation must be"):
        fit_joint(batch.X, batch.U, DynamicsPrior(physics.dynamics),
                  physics=PhysicsLinearisation(np.zeros((3, 4, 6)), np.zeros((3, 4))))


def test_trajopt_with_the_physics_prior_runs_on_the_point_mass(tmp_path):
    from gps.cli import main

    exp = experiment_folder(tmp_path, "point_mass", "traj_opt", 2, {"algorithm.local.dynamics.prior": "gmm+physics",
                                                                   "task.samples_per_condition": 2})
    assert main(["--quiet", "run", str(exp), "--out", str(tmp_path / "run")]) == 0
    assert (tmp_path / "run" / "metrics.jsonl").read_text().count("\n") == 2
