"""The block-pushing task: its scene and state, the relative-point sensors against finite differences,
its metrics and success test, the batched sampling, and a short TrajOpt run."""

from __future__ import annotations

import dataclasses
import json

import mujoco
import numpy as np
import pytest

from agents.panda.kinematics import PandaKinematics
from agents.panda.push import PandaPushConfig, PushTaskConfig
from agents.panda.push_conditions import (BLOCK_HALF, BLOCK_Z, PUSHER_POINTS, PUSHER_RADIUS, STANDOFF, TEST_PUSHES,
                                          TRAINING_PUSHES)
from agents.sensors import NamedJointState, RelativeSitePoints
from gps.costs import StateCostConfig
from gps.samples import SampleBatch
from tests.run_records import experiment_folder, run_experiment, straight_and_resumed
from tests.random_controllers import random_controllers
from tests.test_batch_sampling import assert_identical


@pytest.fixture(scope="module")
def task():
    return PushTaskConfig(agent=PandaPushConfig(T=100)).build()


class TaskSpacePush:
    """A task-space PD on the pusher's tip (torques Jᵀ f, MuJoCo's Jacobian) that walks it, 1 cm per
    step at most, to the point beside the goal where the block would be pushed onto it."""

    def __init__(self, agent, condition):
        self.model, self.data = agent.physics.model.ptr, agent.physics.data.ptr
        self.site = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, "pusher_tip")
        c = agent.config.conditions[condition]
        direction = np.subtract(c.goal, c.block) / np.linalg.norm(np.subtract(c.goal, c.block))
        self.target = np.array([*(np.asarray(c.goal) - direction * (BLOCK_HALF + PUSHER_RADIUS)), BLOCK_Z])

    def act(self, t, x, noise, observation=None):
        J = np.zeros((3, self.model.nv))
        mujoco.mj_jacSite(self.model, self.data, J, None, self.site)
        J, qvel = J[:, :7], self.data.qvel[:7]
        tip = self.data.site_xpos[self.site]
        force = 300.0 * np.clip(self.target - tip, -0.01, 0.01) - 30.0 * (J @ qvel)
        return J.T @ force - 2.0 * qvel


def test_the_pusher_replaces_the_fingers_and_the_block_is_free(task):
    model = task.agent.physics.model.ptr
    assert (model.nq, model.nv, model.nu, model.nmocap) == (14, 13, 7, 1)
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "panda_leftfinger") < 0
    block = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "block")
    assert model.geom_contype[block] == model.geom_conaffinity[block] == 1 and model.geom_friction[block, 0] == 0.4
    assert model.body_mass[model.geom_bodyid[block]] == pytest.approx(0.4)
    goal = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "goal")
    assert model.geom_contype[goal] == model.geom_conaffinity[goal] == 0  # visual only
    assert task.layout.fields == (("joint_pos", 7), ("joint_vel", 7), ("pusher_points", 3), ("pusher_point_vel", 3),
                                  ("block_points", 6), ("block_point_vel", 6))


def test_initial_states_put_the_pusher_behind_the_block_at_its_centre_height(task):
    kinematics = PandaKinematics(PUSHER_POINTS)
    for c, condition in enumerate(task.agent.config.conditions):
        x0 = task.initial_state(c)
        block, goal = np.array([*condition.block, BLOCK_Z]), condition.goal_position
        tip, upper = kinematics.ee_points(np.array(condition.initial_qpos))
        np.testing.assert_allclose(x0[task.layout["pusher_points"]], tip - block, atol=1e-5)
        np.testing.assert_allclose(upper - tip, [0.0, 0.0, 0.08], atol=1e-5)  # vertical
        np.testing.assert_allclose(x0[task.layout["block_points"]][:3], block - goal, atol=1e-4)
        assert 0.10 <= np.linalg.norm(goal - block) <= 0.15
        # on the line from the goal through the block, STANDOFF from the face of the unrotated cube
        away = (block - goal) / np.linalg.norm(block - goal)
        behind = tip - block
        np.testing.assert_allclose(behind, away * np.linalg.norm(behind), atol=1e-4)
        assert np.linalg.norm(behind) == pytest.approx(BLOCK_HALF / np.abs(away).max() + PUSHER_RADIUS + STANDOFF,
                                                       abs=1e-4)
        np.testing.assert_array_equal(x0[task.layout["pusher_point_vel"]], 0.0)
    train = np.array([b for b, _ in TRAINING_PUSHES])
    test = np.array([b for b, _ in TEST_PUSHES])
    assert np.linalg.norm(test[:, None] - train[None], axis=-1).min() >= 0.03
    assert all(0.10 <= np.linalg.norm(np.subtract(g, b)) <= 0.15 for b, g in TEST_PUSHES)


def test_relative_points_and_their_velocities_against_finite_differences(task):
    """Points of the pusher relative to the (moved, turned) block and of the block relative to the goal: the
    velocities the sensors read are the time derivatives of the positions they read."""
    model = task.agent.physics.model.ptr
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    pusher = RelativeSitePoints(model, ["pusher_tip"], "block_centre", "p", "v")
    block = RelativeSitePoints(model, ["block_centre", "block_face"], "goal", "p", "v")
    data.mocap_pos[0] = [0.6, 0.05, BLOCK_Z]
    qpos = task.agent.starts.qpos[0] + np.r_[rng.normal(0.0, 0.2, 7), rng.normal(0.0, 0.03, 3), np.zeros(4)]
    qpos[10:] = [np.cos(0.3), 0.0, 0.0, np.sin(0.3)]  # the block turned by 0.6 rad
    qvel = rng.normal(0.0, 0.5, model.nv)  # arm and block (linear and angular) moving
    eps = 1e-6

    def read(sensor, q):
        data.qpos[:], data.qvel[:] = q, qvel
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        out = np.empty(sum(size for _, size in sensor.fields))
        sensor.read(model, data, out, np.empty((0, model.nv)))
        return out

    for sensor in (pusher, block):
        n = sensor.fields[0][1]
        plus, minus = qpos.copy(), qpos.copy()
        mujoco.mj_integratePos(model, plus, qvel, eps)
        mujoco.mj_integratePos(model, minus, qvel, -eps)
        centre = read(sensor, qpos)
        derivative = (read(sensor, plus)[:n] - read(sensor, minus)[:n]) / (2 * eps)
        np.testing.assert_allclose(centre[n:], derivative, atol=1e-7)
        assert np.abs(centre[n:]).max() > 0.05  # not comparing zeros
    # The block's points are its centre and its +x face's centre, measured from the goal.
    out = read(block, qpos)
    np.testing.assert_allclose(out[:3], qpos[7:10] - data.mocap_pos[0], atol=1e-12)
    np.testing.assert_allclose(out[3:6] - out[:3], BLOCK_HALF * np.array([np.cos(0.6), np.sin(0.6), 0.0]), atol=1e-12)


def test_named_joint_state_reads_the_arm_only_and_rejects_other_joints(task):
    model = task.agent.physics.model.ptr
    with pytest.raises(ValueError, match="hinge or slide"):
        NamedJointState(model, ["block"])
    with pytest.raises(ValueError, match="consecutive"):
        NamedJointState(model, ["panda_joint1", "panda_joint3"])
    with pytest.raises(ValueError, match="joints of the model"):
        NamedJointState(model, ["nope"])
    with pytest.raises(ValueError, match="linearised only when a JointState"):  # the physics prior says why not
        task.agent.linearise_dynamics(np.zeros((2, task.agent.dX)), np.zeros((2, 7)), 0)


def test_a_scripted_push_moves_the_block_onto_the_goal_and_succeeds(task):
    agent = task.agent
    batch = agent.sample(TaskSpacePush(agent, 0), 0, np.zeros((1, agent.T, 7)))
    metrics = task.metrics(batch)
    assert metrics["block_distance"][0] < 0.02 and task.success(batch)[0]
    assert metrics["pusher_distance"][0] < 0.05  # the tip ends against the block
    assert np.linalg.norm(batch.X[0, 0, agent.layout["block_points"]][:3]) > 0.1
    # The replayed scene puts the block where the rollout left it (upright, at the tracked yaw).
    data = agent.physics.data.ptr
    mujoco.mj_kinematics(agent.physics.model.ptr, data)
    last = np.empty(agent.dX)
    agent.observe(last, np.empty((0, agent.physics.model.ptr.nv)))
    qpos = agent.replay_qpos(last[None], 0)[0]
    np.testing.assert_allclose(qpos[:7], data.qpos[:7], atol=1e-12)
    np.testing.assert_allclose(qpos[7:10], data.qpos[7:10], atol=1e-9)
    yaw = lambda q: np.arctan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] ** 2 + q[3] ** 2))  # noqa: E731
    assert yaw(qpos[10:]) == pytest.approx(yaw(data.qpos[10:]), abs=1e-3)


def test_metrics_and_success_from_the_block_and_pusher_points(task):
    X = np.zeros((3, 2, task.agent.dX))
    blocks = np.array([[0.01, 0.02, 0.0], [0.03, 0.01, 0.0], [0.0, 0.0, -0.2]])  # near, 3.2 cm, fallen off
    X[:, -1, task.layout["block_points"].start:task.layout["block_points"].start + 3] = blocks
    X[:, -1, task.layout["pusher_points"]] = [[-0.035, 0.0, 0.0]] * 3
    X[:, 0, task.layout["block_points"]] = 1.0  # only the last step counts
    batch = SampleBatch(X=X, U=np.zeros((3, 2, 7)), noise=np.zeros((3, 2, 7)), layout=task.layout)
    metrics = task.metrics(batch)
    np.testing.assert_allclose(metrics["block_distance"], np.linalg.norm(blocks, axis=1))
    np.testing.assert_allclose(metrics["pusher_distance"], 0.035)
    assert task.success(batch).tolist() == [True, False, False]


def test_the_cost_weighs_the_block_heavier_and_at_the_end(task):
    agent = task.agent
    T = agent.T
    X = np.zeros((2, T, agent.dX))
    X[0, :, agent.layout["block_points"].start] = 0.1  # block 10 cm off
    X[1, :, agent.layout["pusher_points"].start] = 0.1  # pusher 10 cm off
    batch = SampleBatch(X=X, U=np.zeros((2, T, 7)), noise=np.zeros((2, T, 7)), layout=agent.layout)
    expansion = task.cost.evaluate(batch)
    assert expansion.l[0].sum() > 1.5 * expansion.l[1].sum() and expansion.l[0, -1] > 20 * expansion.l[1, -1]
    assert expansion.l[0, -1] > 10 * expansion.l[0, T // 2] > 0  # quadratic ramp, 10 times at the end
    pusher_term = task.cost.terms[1][0].evaluate(batch).l[1]
    np.testing.assert_allclose(pusher_term, pusher_term[0])  # the pusher's weight is constant
    column = agent.layout["block_points"].start
    assert expansion.lx[0, -1, column] > 0 and expansion.lxx[0, -1, column, column] > 0


def test_bad_task_settings_are_refused():
    with pytest.raises(ValueError, match="block_cost must be a StateCostConfig on the 'block_points'"):
        PushTaskConfig(block_cost=StateCostConfig(slice_name="joint_pos", target=(0.0,) * 7))
    with pytest.raises(ValueError, match="block_mass must be > 0"):
        PandaPushConfig(block_mass=0.0)


@pytest.mark.parametrize("threads", [1, 2])
def test_batched_samples_are_the_loops_bit_for_bit(threads):
    task = PushTaskConfig(agent=PandaPushConfig(T=30)).build()
    agent = task.agent
    rng = np.random.default_rng(7)
    controllers = random_controllers(agent, rng, gain=0.02, sigma=2.0)
    noises = [agent.make_noise(rng, 2) for _ in controllers]
    conditions = list(range(agent.n_conditions))
    reference = [agent.sample(c, m, e) for c, m, e in zip(controllers, conditions, noises)]
    batched = agent.sample_many(controllers, conditions, noises, threads=threads)
    assert_identical(reference, batched, task.cost)
    assert all(np.ptp(b.X[:, :, :7], axis=1).max() > 0.1 for b in batched)


def test_a_short_push_run_records_its_metrics_and_success(tmp_path, monkeypatch):
    import matplotlib.pyplot as plt

    panels = []
    close = plt.close

    def keep_panels(fig):
        panels.append([(axes.get_xlabel(), axes.get_ylabel(), axes) for axes in fig.axes])
        close(fig)

    monkeypatch.setattr(plt, "close", keep_panels)
    exp = experiment_folder(tmp_path, "push_block", "traj_opt", 1, {"task.samples_per_condition": 2, "task.agent.T": 20})
    run_dir = tmp_path / "run"
    records = run_experiment(exp, run_dir)
    assert len(records) == 1
    record = records[0]
    assert len(record["block_distance"]) == len(record["pusher_distance"]) == len(record["success_rate"]) == 4
    assert record["success_rate"] == [0.0] * 4  # 1 s of the initial controllers moves no block 9 cm
    assert all(0.05 < d < 0.15 for d in record["block_distance"])
    for name in ("block_distance.png", "pusher_distance.png", "success_rate.png", "paths.png"):
        assert (run_dir / "plots" / name).stat().st_size > 1000
    # paths.png: the block seen from above and its distance to the goal over time, not a flat x–z line.
    (top, against_time), = [p for p in panels if len(p) == 2]
    assert top[:2] == ("x [m]", "y [m]") and against_time[:2] == ("time [s]", "distance to goal [m]")
    lines = [line for collection in against_time[2].collections if hasattr(collection, "get_segments")
             for line in collection.get_segments()]
    assert len(lines) == 4 * 2 and all(line[0, 0] == 0.0 and np.isclose(line[-1, 0], 19 * 0.05) for line in lines)
    final = np.array([line[-1, 1] for line in lines]).reshape(4, 2)  # condition by condition
    np.testing.assert_allclose(final.mean(axis=1), record["block_distance"])


def test_push_conditions_are_solved_once_per_process():
    from agents.panda.push_conditions import default_push_conditions, push_conditions

    first = default_push_conditions()
    assert default_push_conditions() is first
    assert push_conditions([list(b) for b, _ in TRAINING_PUSHES], [list(g) for _, g in TRAINING_PUSHES]) is first
    with pytest.raises(ValueError, match="is where the block"):
        push_conditions([(0.5, 0.0)], [(0.5, 0.0)])
    assert dataclasses.is_dataclass(first[0])


def test_video_frames_show_the_block_where_the_state_puts_it(task):
    from agents.rendering import RenderingUnavailableError

    agent = task.agent
    x0 = agent.initial_state(0)
    moved = x0.copy()
    moved[agent.layout["block_points"]] -= np.tile([-0.1, 0.0, 0.0], 2)  # the block 10 cm along +x
    try:
        frames = agent.render_frames(np.stack([x0, x0, moved]), 0, height=120, width=160)
    except RenderingUnavailableError as error:
        pytest.skip(f"no OpenGL backend: {error}")
    assert frames.shape == (3, 120, 160, 3)
    np.testing.assert_array_equal(frames[0], frames[1])
    assert np.abs(frames[2].astype(int) - frames[0]).sum(axis=-1).astype(bool).sum() > 50  # the block moved
    np.testing.assert_allclose(agent.replay_qpos(moved[None], 0)[0, 7:10], np.r_[0.55, -0.1, BLOCK_Z], atol=1e-9)


def test_the_gym_environment_visits_the_gps_rollouts_states_and_earns_minus_its_cost():
    import gymnasium

    import agents.gym_env  # noqa: F401  (registers the environments)
    import hyperparams.push_block
    from tests.test_gym_env import FixedActions

    env = gymnasium.make("gps/PushBlock-v0").unwrapped
    task = hyperparams.push_block.task.build()
    agent = task.agent
    actions = 0.3 * np.random.default_rng(0).uniform(-1.0, 1.0, (agent.T, agent.dU))
    batch = agent.sample(FixedActions(actions * agent.action_limits), 2, np.zeros((1, agent.T, agent.dU)))
    env.reset(seed=1, options={"condition": 2})
    rewards = [env.step(a)[1] for a in actions]
    np.testing.assert_allclose(env.episode.X, batch.X, rtol=0, atol=1e-12)
    np.testing.assert_allclose(-np.array(rewards), task.cost.evaluate(batch).l[0], rtol=1e-12, atol=1e-12)


def test_an_interrupted_push_run_resumes_bit_identically(tmp_path):
    exp = experiment_folder(tmp_path, "push_block", "traj_opt", 2, {"task.samples_per_condition": 2, "task.agent.T": 20,
                                                                   "task.agent.block_mass": 0.3})
    _, resumed, _ = straight_and_resumed(tmp_path, exp, 2)
    assert json.loads((resumed / "config.json").read_text())["task"]["agent"]["block_mass"] == 0.3
