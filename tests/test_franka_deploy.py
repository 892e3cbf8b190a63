"""The deployment layer's parts that need no robot: the robot model written for franka-sim, the
state rebuilt from the joints, the torque shaping, the joint margins and the move to the start."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from agents.franka.deploy import DeployConfig
from agents.franka.observation import ReachObservation
from agents.franka.safety import JointGuard, TorqueShaper
from agents.franka.sim_model import franka_sim_mjcf
from agents.franka.start_motion import StartMotion
from agents.panda.kinematics import PandaKinematics
from agents.panda.model import ARM_JOINTS, urdf_joint_limits, urdf_velocity_limits
from gps.errors import ConfigError, UserError
from gps.samples import StateLayout
from hyperparams import arm_reach_mdgps


class RandomTorques:
    """Smooth random torques, so that a rollout passes through moving states."""

    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def act(self, t, x, noise):
        return self.rng.normal(0.0, 4.0, 7) * np.array([1, 1, 1, 1, 0.2, 0.2, 0.2])


def test_the_rebuilt_state_equals_the_simulated_agents_along_a_rollout():
    task = arm_reach_mdgps.task.build()
    for condition in (0, 5):
        batch = task.agent.sample(RandomTorques(condition), condition, np.zeros((1, task.config.agent.T, 7)))
        observe = ReachObservation(task.layout, task.target(condition))
        X = batch.X[0]
        assert np.abs(X[:, 7:14]).max() > 0.1  # the arm moves
        rebuilt = np.stack([observe(x[:7], x[7:14]) for x in X])
        np.testing.assert_allclose(rebuilt, X, atol=1e-9, rtol=0)
        assert observe.tcp_distance(X[-1, :7]) == pytest.approx(np.linalg.norm(X[-1, 14:17]), abs=1e-9)


def test_a_state_the_joints_cannot_measure_is_refused():
    layout = StateLayout((("joint_pos", 7), ("joint_vel", 7), ("block_pos", 3)))
    with pytest.raises(UserError, match="block_pos"):
        ReachObservation(layout, np.zeros(3))


def test_the_franka_sim_model_has_the_names_it_needs_and_no_actuators():
    model = mujoco.MjModel.from_xml_string(franka_sim_mjcf())
    assert model.nu == 0 and model.nq == 7
    assert [model.joint(i).name for i in range(7)] == list(ARM_JOINTS)
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "panda_link7") >= 0
    for index in range(8):
        assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"panda_link{index}_collision") >= 0
    np.testing.assert_allclose(model.dof_damping, 0.5)
    np.testing.assert_allclose(model.dof_armature, 0.1)
    assert model.opt.timestep == pytest.approx(1e-3)


def test_the_robot_sides_gravity_compensation_is_the_pinocchio_models_gravity():
    """franka-sim compensates gravity with MuJoCo's gravcomp on the written model; the policies were
    trained on exact compensation, which pinocchio's g(q) of the same URDF is."""
    model = mujoco.MjModel.from_xml_string(franka_sim_mjcf())
    data = mujoco.MjData(model)
    kinematics = PandaKinematics()
    lower, upper = urdf_joint_limits()
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(20):
        q = rng.uniform(lower, upper)
        data.qpos[:] = q
        mujoco.mj_forward(model, data)
        gravity = kinematics.gravity_torques(q)
        assert np.abs(gravity).max() > 1.0
        worst = max(worst, np.abs(data.qfrc_gravcomp - gravity).max())
    assert worst < 1e-3  # N·m: the MJCF keeps six digits of each inertia


def test_the_torque_shaper_clips_and_never_steps_faster_than_its_rate():
    limits = np.array([87.0] * 4 + [12.0] * 3)
    shaper = TorqueShaper(limits, max_rate=800.0)
    target = np.array([100.0, -30.0, 0.5, 0.0, 20.0, -20.0, 1.0])
    sent = np.stack([shaper(target) for _ in range(200)])
    steps = np.abs(np.diff(np.vstack([np.zeros(7), sent]), axis=0))
    assert steps.max() <= 0.8 + 1e-12
    np.testing.assert_allclose(sent[-1], np.clip(target, -limits, limits))
    assert not shaper.at_rest()
    for _ in range(200):
        shaper(np.zeros(7))
    assert shaper.at_rest()


def test_the_torque_shaper_off_only_clips():
    shaper = TorqueShaper(np.full(7, 12.0), max_rate=800.0, enabled=False)
    np.testing.assert_array_equal(shaper(np.full(7, 20.0)), np.full(7, 12.0))


def test_the_joint_guard_names_the_joint_and_the_limit():
    lower, upper = urdf_joint_limits()
    guard = JointGuard(lower, upper, urdf_velocity_limits(), 0.05, 0.9)
    middle = (lower + upper) / 2
    assert guard.breach(middle, np.zeros(7)) is None
    near = middle.copy()
    near[3] = upper[3] - 0.01
    assert "joint 4" in guard.breach(near, np.zeros(7)) and "upper limit" in guard.breach(near, np.zeros(7))
    fast = np.zeros(7)
    fast[5] = -0.95 * urdf_velocity_limits()[5]
    assert "joint 6" in guard.breach(middle, fast)


def test_the_start_motion_is_a_minimum_jerk_path_at_the_asked_peak_speed():
    q_from = np.zeros(7)
    q_to = np.array([0.4, -0.2, 0.1, -0.8, 0.0, 0.3, 0.2])
    motion = StartMotion(q_from, q_to, inertia=np.ones(7), peak_speed=0.5)
    times = np.linspace(0.0, motion.duration, 2001)
    q, dq = map(np.stack, zip(*(motion.reference(t) for t in times)))
    np.testing.assert_allclose(q[0], q_from)
    np.testing.assert_allclose(q[-1], q_to, atol=1e-12)
    np.testing.assert_allclose(dq[[0, -1]], 0.0, atol=1e-12)
    assert np.abs(dq).max() == pytest.approx(0.5, rel=1e-4)
    np.testing.assert_allclose(np.gradient(q, times, axis=0)[1:-1], dq[1:-1], atol=1e-5)
    assert np.allclose(motion.torque(motion.duration + 1.0, q_to, np.zeros(7)), 0.0)


def test_deploy_config_ranges():
    with pytest.raises(ConfigError, match="rate_margin"):
        DeployConfig(rate_margin=1.5)
    with pytest.raises(ConfigError, match="duration"):
        DeployConfig(duration=0.0)
