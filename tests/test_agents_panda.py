"""The torque-controlled Panda reach agent: scene, state, rollouts, failures, rendering."""

import dataclasses

import mujoco
import numpy as np
import pytest

from agents.errors import SimulationError
from agents.panda import PandaReachAgent, PandaReachConfig, ReachCondition, default_reach_conditions, default_test_conditions
from agents.panda.kinematics import PandaKinematics
from agents.panda.reach import final_distance
from agents.panda.model import CAMERA, EE_SITES
from agents.rendering import RenderingUnavailableError
from gps.controllers import LinearGaussianController
from gps.noise import make_noise

URDF_EFFORT = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])


class ConstantPolicy:
    def __init__(self, u):
        self.u = np.asarray(u, dtype=float)

    def act(self, t, x, noise, observation=None):
        return self.u.copy()


def noisy_controller(agent, sigma=1.0):
    T, dU, dX = agent.T, agent.dU, agent.dX
    return LinearGaussianController.from_covariance(
        np.zeros((T, dU, dX)), np.zeros((T, dU)), np.tile(np.eye(dU) * sigma**2, (T, 1, 1))
    )


@pytest.fixture(scope="module")
def agent():
    return PandaReachAgent(PandaReachConfig(T=20))


def test_scene_has_seven_torque_motors_at_urdf_limits(agent):
    model = agent.physics.model.ptr
    assert (model.nq, model.nv, model.nu) == (7, 7, 7)
    np.testing.assert_array_equal(agent.torque_limits, URDF_EFFORT)
    np.testing.assert_array_equal(model.actuator_ctrlrange, np.stack([-URDF_EFFORT, URDF_EFFORT], axis=1))
    np.testing.assert_array_equal(model.actuator_forcerange, np.stack([-URDF_EFFORT, URDF_EFFORT], axis=1))
    assert model.actuator_ctrllimited.all() and model.actuator_forcelimited.all()
    np.testing.assert_array_equal(model.actuator_gear[:, 0], 1.0)
    assert not model.jnt_actgravcomp.any()  # compensation stays outside the torque limits
    assert model.body_gravcomp[1:].sum() >= 10  # every robot body
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, CAMERA) >= 0
    assert model.nmocap == 1


def test_zero_torque_holds_the_arm_still_for_one_second(agent):
    assert agent.T * agent.dt == pytest.approx(1.0)
    for c in range(agent.n_conditions):
        batch = agent.sample(ConstantPolicy(np.zeros(7)), c, np.zeros((1, agent.T, 7)))
        drift = np.abs(batch.state("joint_pos")[0] - np.array(agent.config.conditions[c].initial_qpos)).max()
        assert drift < 1e-2, f"condition {c} drifted {drift} rad"


def test_without_gravity_compensation_the_arm_falls():
    agent = PandaReachAgent(PandaReachConfig(T=20))
    agent.physics.model.ptr.body_gravcomp[:] = 0.0
    batch = agent.sample(ConstantPolicy(np.zeros(7)), 0, np.zeros((1, agent.T, 7)))
    assert np.abs(batch.state("joint_pos")[0, -1] - batch.state("joint_pos")[0, 0]).max() > 0.1


def test_state_layout_and_initial_state(agent):
    assert agent.layout.fields == (("joint_pos", 7), ("joint_vel", 7), ("ee_points", 9), ("ee_point_vel", 9))
    assert (agent.dX, agent.dU, agent.T, agent.dt) == (32, 7, 20, 0.05)
    assert [agent.layout[n] for n in agent.layout.names] == [slice(0, 7), slice(7, 14), slice(14, 23), slice(23, 32)]
    kinematics = PandaKinematics()
    for c in range(agent.n_conditions):
        condition = agent.config.conditions[c]
        x0 = agent.initial_state(c)
        np.testing.assert_allclose(x0[0:7], condition.initial_qpos)
        np.testing.assert_array_equal(x0[7:14], 0.0)
        expected = kinematics.ee_points(np.array(condition.initial_qpos)) - np.array(condition.target)
        np.testing.assert_allclose(x0[14:23], expected.ravel(), atol=1e-9)
        np.testing.assert_allclose(x0[23:32], 0.0, atol=1e-12)
        start_distance = np.linalg.norm(expected[0])
        assert 0.3 <= start_distance <= 0.5
        assert condition.target[0] > 0.3 and condition.target[2] > 0.1


def test_sample_shapes_and_determinism(agent):
    noise = make_noise(np.random.default_rng(0), 3, agent.T, agent.dU, 1.5)
    policy = noisy_controller(agent)
    a = agent.sample(policy, 1, noise)
    b = agent.sample(policy, 1, noise)
    assert a.X.shape == (3, agent.T, 32) and a.U.shape == (3, agent.T, 7) and a.noise.shape == (3, agent.T, 7)
    assert a.ee_jacobians.shape == (3, agent.T, 9, 7)
    np.testing.assert_array_equal(a.X, b.X)
    np.testing.assert_array_equal(a.U, b.U)
    np.testing.assert_array_equal(a.ee_jacobians, b.ee_jacobians)
    np.testing.assert_array_equal(a.U, noise)  # K = 0, k = 0, Σ = I: u = ε (within the limits)
    assert not np.array_equal(a.X[0], a.X[1])
    np.testing.assert_array_equal(a.X[:, 0], np.broadcast_to(agent.initial_state(1), (3, 32)))
    distances = final_distance(a)
    assert distances.shape == (3,)
    np.testing.assert_allclose(distances, np.linalg.norm(a.X[:, -1, 14:17], axis=1))


def test_jacobians_match_finite_differences(agent):
    batch = agent.sample(noisy_controller(agent, 2.0), 2, make_noise(np.random.default_rng(1), 1, agent.T, 7, 1.5))
    model = agent.physics.model.ptr
    data = mujoco.MjData(model)

    def points(q):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        return np.concatenate([data.site(name).xpos for name, _ in EE_SITES])

    for t in (0, agent.T // 2, agent.T - 1):
        q = batch.state("joint_pos")[0, t]
        h = 1e-6
        numeric = np.stack([(points(q + h * e) - points(q - h * e)) / (2 * h) for e in np.eye(7)], axis=1)
        np.testing.assert_allclose(batch.ee_jacobians[0, t], numeric, atol=1e-7)


def test_point_velocities_match_finite_differences_of_points(agent):
    batch = agent.sample(noisy_controller(agent, 0.3), 0, make_noise(np.random.default_rng(2), 1, agent.T, 7, 2.0))
    points, velocities = batch.state("ee_points")[0], batch.state("ee_point_vel")[0]
    # Trapezoidal rule over one control period: Δp ≈ dt (v_t + v_{t+1}) / 2.
    mean_velocity = 0.5 * (velocities[1:] + velocities[:-1])
    error = np.linalg.norm((points[1:] - points[:-1]) / agent.dt - mean_velocity) / np.linalg.norm(mean_velocity)
    assert np.linalg.norm(mean_velocity) > 0.1
    assert error < 0.05, f"relative error {error}"


def test_actions_are_clipped_to_the_torque_limits():
    agent = PandaReachAgent(PandaReachConfig(T=3))
    batch = agent.sample(ConstantPolicy(np.full(7, 1e3)), 0, np.zeros((2, 3, 7)))
    np.testing.assert_array_equal(batch.U, np.broadcast_to(URDF_EFFORT, (2, 3, 7)))
    batch = agent.sample(ConstantPolicy(np.full(7, -1e3)), 0, np.zeros((1, 3, 7)))
    np.testing.assert_array_equal(batch.U, np.broadcast_to(-URDF_EFFORT, (1, 3, 7)))


def test_blow_up_raises_simulation_error_naming_where():
    agent = PandaReachAgent(PandaReachConfig(T=5, max_qacc=1.0))
    with pytest.raises(SimulationError, match=r"condition 1, sample 0, step 0"):
        agent.sample(ConstantPolicy(np.full(7, 1e3)), 1, np.zeros((2, 5, 7)))


def test_nan_action_raises_simulation_error(agent):
    with pytest.raises(SimulationError, match=r"condition 0, sample 0, step 0.*non-finite"):
        agent.sample(ConstantPolicy(np.full(7, np.nan)), 0, np.zeros((1, agent.T, 7)))


def test_mujoco_instability_is_detected(agent):
    class Exploding:
        def act(self, t, x, noise, observation=None):
            if t == 3:  # corrupt the simulator state mid-rollout
                agent.physics.data.ptr.qvel[:] = 1e12
            return np.zeros(7)

    with pytest.raises(SimulationError, match=r"condition 0, sample 0, step 3"):
        agent.sample(Exploding(), 0, np.zeros((1, agent.T, 7)))


def test_noise_shape_is_checked(agent):
    with pytest.raises(ValueError, match="noise"):
        agent.sample(ConstantPolicy(np.zeros(7)), 0, np.zeros((1, agent.T + 1, 7)))
    with pytest.raises(IndexError, match="condition 9"):
        agent.sample(ConstantPolicy(np.zeros(7)), 9, np.zeros((1, agent.T, 7)))


@pytest.mark.parametrize(
    "field, value",
    [("T", 0), ("T", 2.5), ("control_period", 0.0123), ("physics_timestep", -1.0), ("max_qacc", 0.0),
     ("noise_smoothing", -1.0), ("joint_damping", float("nan")), ("integrator", "leapfrog"), ("conditions", ())],
)
def test_config_validation_names_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        dataclasses.replace(PandaReachConfig(), **{field: value})


def test_condition_validation():
    with pytest.raises(ValueError, match="initial_qpos"):
        ReachCondition(initial_qpos=(0.0,) * 6, target=(0.5, 0.0, 0.3))
    with pytest.raises(ValueError, match="target"):
        ReachCondition(initial_qpos=(0.0,) * 7, target=(0.5, float("nan"), 0.3))


def test_default_conditions(agent):
    train, test = default_reach_conditions(), default_test_conditions(8)
    assert len(train) == 4 and len(test) == 8
    assert len({c.initial_qpos for c in train}) == 4
    assert not {c.target for c in train} & {c.target for c in test}
    assert default_test_conditions(8) == test  # deterministic
    info = agent.condition_info(0)
    assert info == {"initial_qpos": list(train[0].initial_qpos), "target": list(train[0].target)}


def test_condition_sets_are_built_once_per_process():
    """The FK/IK behind a condition set runs once: a second request returns the very same tuple."""
    from agents.panda.conditions import planar_reach_conditions, random_reach_conditions

    assert default_reach_conditions() is default_reach_conditions()
    assert default_test_conditions(8) is random_reach_conditions(8, 1234)
    train = planar_reach_conditions(2, seed=3, x_range=(0.35, 0.55), y_range=(-0.2, 0.2))
    assert planar_reach_conditions(2, 3, 0.25, [0.35, 0.55], [-0.2, 0.2]) is train  # lists are fine too
    test = planar_reach_conditions(2, seed=4, min_separation=0.03, exclude=list(train))
    assert planar_reach_conditions(2, seed=4, min_separation=0.03, exclude=train) is test


def test_raw_step_throughput_is_positive(agent):
    assert agent.raw_step_throughput(500) > 1000.0


def test_render_shows_the_arm_and_moves_with_the_target(agent):
    q = np.array(agent.config.conditions[0].initial_qpos)
    try:
        image = agent.render(0, q, height=48, width=64)
    except RenderingUnavailableError as error:
        pytest.skip(f"no OpenGL backend: {error}")
    assert image.shape == (48, 64, 3) and image.dtype == np.uint8
    assert image.std() > 5.0
    other_target = agent.render(3, q, height=48, width=64)
    assert np.abs(image.astype(int) - other_target).sum() > 0


def test_reach_joint_limit_terms_match_the_urdf_and_the_mujoco_model():
    """The optional joint-limit and joint-centring terms of the reach cost: zero inside the margins and at
    mid-range respectively, and the URDF limits they use are the ones MuJoCo enforces."""
    from agents.panda.model import urdf_joint_limits
    from agents.panda.reach import ReachTaskConfig
    from gps.samples import SampleBatch

    lower, upper = urdf_joint_limits()
    config = ReachTaskConfig(agent=PandaReachConfig(T=5), joint_limit_weight=20.0, joint_limit_margin=0.2,
                             joint_centring_weight=0.5)
    task = config.build()
    np.testing.assert_allclose(task.agent.physics.model.jnt_range[:7], np.stack([lower, upper], axis=1), atol=1e-6)
    limit_term, centring_term = task.cost.terms[-2][0], task.cost.terms[-1][0]
    X = np.zeros((2, 5, task.agent.dX))
    X[0, :, :7] = (lower + upper) / 2
    X[1, :, :7] = (lower + upper) / 2
    X[1, :, 3] = upper[3] + 0.1  # 0.3 rad beyond the margin of joint 4
    batch = SampleBatch(X=X, U=np.zeros((2, 5, 7)), noise=np.zeros((2, 5, 7)), layout=task.agent.layout)
    np.testing.assert_allclose(limit_term.evaluate(batch).l, [[0.0] * 5, [0.5 * 20.0 * 0.3 ** 2] * 5])
    half_range = (upper[3] - lower[3]) / 2
    np.testing.assert_allclose(centring_term.evaluate(batch).l[1], 0.5 * 0.5 * ((upper[3] + 0.1 - (lower[3] + upper[3]) / 2)
                                                                               / half_range) ** 2)
    assert not centring_term.evaluate(batch).l[0].any()
    assert len(ReachTaskConfig(agent=PandaReachConfig(T=5)).build().cost.terms) == 3  # both off by default
    with pytest.raises(ValueError, match="joint_limit_weight"):
        ReachTaskConfig(joint_limit_weight=float("inf"))
