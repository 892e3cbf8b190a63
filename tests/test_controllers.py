"""Tests of the initial controllers (init_lqr, init_pd)."""

from __future__ import annotations

import numpy as np
import pytest

from gps.algorithms.initial import init_lqr, init_pd

DT = 0.05
DX, DU = 7, 2  # [q (2), q̇ (2), three other state dimensions]
POS, VEL = slice(0, 2), slice(2, 4)


def x0() -> np.ndarray:
    return np.array([0.3, -0.7, 0.0, 0.0, 1.0, 2.0, 3.0])


def simulate_double_integrator(controller, start: np.ndarray, gains: np.ndarray, noise_scale: float = 0.0,
                               seed: int = 0) -> np.ndarray:
    """States (T, dX) of q += dt q̇, q̇ += dt·gains·u under the controller (loop over time: sequential)."""
    rng = np.random.default_rng(seed)
    x = start.copy()
    states = []
    for t in range(controller.T):
        states.append(x.copy())
        u = controller.act(t, x, noise_scale * rng.normal(size=DU))
        q, qdot = x[POS].copy(), x[VEL].copy()
        x[POS] = q + DT * qdot
        x[VEL] = qdot + DT * gains * u
    return np.array(states)


@pytest.mark.parametrize("factory", ["lqr", "pd"])
def test_shapes_and_pd_covariances(factory):
    T = 50
    if factory == "lqr":
        controller = init_lqr(x0(), DT, T, DU, POS, VEL, init_gains=np.array([2.0, 0.5]), init_var=0.3,
                              stiffness=10.0, stiffness_vel=0.5, final_weight=10.0)
        np.testing.assert_allclose(controller.cov, np.broadcast_to(np.diag(0.3 / np.array([4.0, 0.25])),
                                                                   (T, DU, DU)))
    else:
        controller = init_pd(x0(), T, DU, POS, VEL, kp=np.array([5.0, 3.0]), kd=1.0, init_var=0.2)
        np.testing.assert_allclose(controller.cov, np.broadcast_to(0.2 * np.eye(DU), (T, DU, DU)))
    assert controller.K.shape == (T, DU, DX) and controller.k.shape == (T, DU) and controller.cov.shape == (T, DU, DU)
    assert np.all(np.linalg.eigvalsh(controller.cov) > 0)
    np.testing.assert_allclose(controller.chol @ np.swapaxes(controller.chol, -1, -2), controller.cov, atol=1e-12)
    np.testing.assert_allclose(controller.K[:, :, 4:], 0.0, atol=1e-12)  # unjointed dimensions are ignored


@pytest.mark.parametrize("factory", ["lqr", "pd"])
def test_holds_a_double_integrator_near_x0(factory):
    T, gains = 200, np.array([1.0, 1.0])
    if factory == "lqr":
        controller = init_lqr(x0(), DT, T, DU, POS, VEL, init_gains=gains, init_var=1.0, stiffness=100.0,
                              stiffness_vel=0.05, final_weight=1.0)
    else:
        controller = init_pd(x0(), T, DU, POS, VEL, kp=20.0, kd=6.0, init_var=1.0)
    # At x0 the mean action is zero: the state stays put.
    still = simulate_double_integrator(controller, x0(), gains)
    np.testing.assert_allclose(still[:, POS], np.broadcast_to(x0()[POS], (T, 2)), atol=1e-6)
    # From a displaced start it returns to q0; with exploration noise it stays near.
    start = x0()
    start[POS] += np.array([0.2, -0.1])
    states = simulate_double_integrator(controller, start, gains)
    assert np.all(np.abs(states[-20:, POS] - x0()[POS]) < 0.02)
    noisy = simulate_double_integrator(controller, x0(), gains, noise_scale=0.3)
    assert np.all(np.abs(noisy[:, POS] - x0()[POS]) < 0.1)


def test_init_lqr_matches_berkeley_structure_for_unit_gains():
    controller = init_lqr(x0(), DT, 30, DU, POS, VEL, init_gains=1.0, init_var=1.0)
    K = controller.K[0]
    # Joints are decoupled: each action feeds back on its own joint only, with negative gains.
    assert K[0, 1] == pytest.approx(0.0, abs=1e-12) and K[0, 3] == pytest.approx(0.0, abs=1e-12)
    assert K[0, 0] < 0 and K[0, 2] < 0
    np.testing.assert_allclose(controller.K[0] @ x0() + controller.k[0], 0.0, atol=1e-10)


def test_bad_arguments_are_rejected():
    with pytest.raises(ValueError, match="joint_pos"):
        init_pd(x0(), 10, 3, POS, VEL)
    with pytest.raises(ValueError, match="init_gains"):
        init_lqr(x0(), DT, 10, DU, POS, VEL, init_gains=np.array([1.0, -1.0]))
    with pytest.raises(ValueError, match="init_var"):
        init_pd(x0(), 10, DU, POS, VEL, init_var=0.0)
