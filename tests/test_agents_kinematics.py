"""Pinocchio and MuJoCo describe the same Panda: end-effector points and gravity agree."""

import mujoco
import numpy as np
import pytest

from agents.panda.kinematics import PandaKinematics
from agents.panda.model import ARM_JOINTS, EE_SITES, PandaSceneConfig, build_panda_model


@pytest.fixture(scope="module")
def kinematics():
    return PandaKinematics()


@pytest.fixture(scope="module")
def mujoco_model():
    return build_panda_model(PandaSceneConfig())


def random_configurations(kinematics, n=20, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(kinematics.lower_limits, kinematics.upper_limits, size=(n, 7))


def test_joint_limits_match(kinematics, mujoco_model):
    ranges = np.array([mujoco_model.joint(name).range for name in ARM_JOINTS])
    np.testing.assert_allclose(ranges[:, 0], kinematics.lower_limits)
    np.testing.assert_allclose(ranges[:, 1], kinematics.upper_limits)


def test_end_effector_points_agree(kinematics, mujoco_model):
    data = mujoco.MjData(mujoco_model)
    for q in random_configurations(kinematics):
        data.qpos[:] = q
        mujoco.mj_kinematics(mujoco_model, data)
        mujoco_points = np.stack([data.site(name).xpos for name, _ in EE_SITES])
        np.testing.assert_allclose(kinematics.ee_points(q), mujoco_points, atol=1e-6, rtol=0)


def test_end_effector_points_are_distinct_and_not_collinear(kinematics):
    p = kinematics.ee_points(np.zeros(7) + kinematics.lower_limits / 2 + kinematics.upper_limits / 2)
    np.testing.assert_allclose(np.linalg.norm(p[1:] - p[0], axis=1), 0.05, atol=1e-12)
    assert np.linalg.norm(np.cross(p[1] - p[0], p[2] - p[0])) > 1e-3


def test_gravity_agrees_with_mujoco_bias_and_gravcomp(kinematics, mujoco_model):
    data = mujoco.MjData(mujoco_model)
    for q in random_configurations(kinematics, seed=1):
        data.qpos[:] = q
        data.qvel[:] = 0.0  # at rest the bias force is pure gravity
        mujoco.mj_forward(mujoco_model, data)
        g = kinematics.gravity_torques(q)
        assert np.abs(g).max() > 1.0  # a meaningful comparison, not 0 == 0
        np.testing.assert_allclose(data.qfrc_bias, g, atol=1e-8, rtol=1e-8)
        # ...and MuJoCo's gravity compensation cancels exactly that.
        np.testing.assert_allclose(data.qfrc_gravcomp, g, atol=1e-8, rtol=1e-8)
