"""The reach's world-frame tool points (``world_points``) and its random scenes
(``ReachTask.random_scenes``): what arm_reach_vision's image policy regresses its estimate of the
tool relative to the target on."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from agents.camera import project_to_pixels
from agents.panda.kinematics import PandaKinematics
from agents.panda.model import CAMERA
from agents.panda.reach import PandaReachAgent, ReachTaskConfig
from agents.rendering import RenderingUnavailableError
from tests.random_controllers import random_controllers


def red_mask(image_chw: np.ndarray) -> np.ndarray:
    """Pixels of the red target: red well above green and blue, (H, W) bool."""
    image = image_chw.astype(int)
    return (image[0] > image[1] + 80) & (image[0] > image[2] + 80)


@pytest.fixture(scope="module")
def vision():
    import hyperparams.arm_reach_vision as vision

    return vision


@pytest.fixture(scope="module")
def small_task(vision):
    """arm_reach_vision's task at 32×32 with 2 steps and its first 4 conditions."""
    config = dataclasses.replace(vision.task, agent=dataclasses.replace(
        vision.task.agent, T=2, conditions=vision.task.agent.conditions[:4],
        camera=dataclasses.replace(vision.task.agent.camera, height=32, width=32)))
    try:
        return config.build()
    except RenderingUnavailableError as error:
        pytest.skip(f"no OpenGL backend: {error}")


def test_world_points_follow_the_state_and_are_the_target_relative_points_shifted(vision):
    config = dataclasses.replace(vision.task.agent, T=15, camera=None, conditions=vision.task.agent.conditions[:2])
    agent = PandaReachAgent(config)
    plain = PandaReachAgent(dataclasses.replace(config, world_points=False))
    assert agent.layout.fields == plain.layout.fields + (("ee_world_points", 9),)
    np.testing.assert_array_equal(agent.initial_state(1)[:plain.dX], plain.initial_state(1))
    rng = np.random.default_rng(0)
    controllers = random_controllers(agent, rng, gain=0.02, sigma=2.0, count=2)
    kinematics = PandaKinematics()
    for condition, controller in enumerate(controllers):
        batch = agent.sample(controller, condition, agent.make_noise(rng, 2))
        world, q = batch.state("ee_world_points"), batch.state("joint_pos")
        assert np.ptp(world, axis=1).max() > 0.05  # the arm moved
        expected = np.array([[kinematics.ee_points(q[n, t]).ravel() for t in range(agent.T)] for n in range(2)])
        np.testing.assert_allclose(world, expected, atol=1e-9)
        target = np.tile(config.conditions[condition].target, 3)
        np.testing.assert_allclose(world, batch.state("ee_points") + target, atol=1e-12)


def test_random_scenes_put_the_target_in_its_box_and_the_arm_on_the_way_to_it(small_task):
    states, images = small_task.random_scenes(40, seed=3)
    layout = small_task.layout
    assert states.shape == (40, small_task.agent.dX) and images.shape == (40, 3, 32, 32) and images.dtype == np.uint8
    again, again_images = small_task.random_scenes(40, seed=3)
    np.testing.assert_array_equal(again, states)
    np.testing.assert_array_equal(again_images, images)
    assert not np.array_equal(small_task.random_scenes(40, seed=4)[0], states)
    np.testing.assert_array_equal(states[:, layout["joint_vel"]], 0.0)
    targets = (states[:, layout["ee_world_points"]] - states[:, layout["ee_points"]]).reshape(40, 3, 3)
    np.testing.assert_allclose(targets, np.broadcast_to(targets[:, :1], targets.shape), atol=1e-12)
    low, high = np.asarray(small_task.config.scene_targets)
    assert np.all(targets[:, 0] >= low - 1e-12) and np.all(targets[:, 0] <= high + 1e-12)
    # Spread over the box, not at the training targets.
    assert np.ptp(targets[:, 0, 0]) > 0.1 and np.ptp(targets[:, 0, 1]) > 0.3
    # The arm at its start, on its way and at the target (within the joint perturbation's reach).
    distance = np.linalg.norm(states[:, layout["ee_points"]][:, :3], axis=1)
    assert (distance < 0.06).sum() >= 5 and (distance > 0.15).sum() >= 5


def test_random_scenes_show_the_target_where_it_projects(small_task):
    """Where the arm does not cover it, the red target's pixels centre on its projection: the image
    holds what the estimate must find."""
    states, images = small_task.random_scenes(30, seed=5)
    layout = small_task.layout
    targets = states[:, layout["ee_world_points"]][:, :3] - states[:, layout["ee_points"]][:, :3]
    model = small_task.agent.physics.model.ptr
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    located = 0
    for image, target in zip(images, targets):
        mask = red_mask(image)
        if mask.sum() < 3:  # covered by the arm
            continue
        rows, columns = np.nonzero(mask)
        pixel = project_to_pixels(model, data, CAMERA, target, 32, 32)
        assert np.linalg.norm(np.array([columns.mean(), rows.mean()]) + 0.5 - pixel) < 2.0
        located += 1
    assert located >= 20


def test_scene_aim_spread_heads_the_arm_beside_the_target(small_task):
    """With ``scene_aim_spread`` the arm reaches toward points around the target instead of the
    target itself, so the arm's pose no longer tells where the target is: the scenes nearest their
    targets end farther from them than without it."""
    assert small_task.config.scene_aim_spread > 0
    aimed = dataclasses.replace(small_task.config, scene_aim_spread=0.0).build()

    def nearest_quarter(task) -> float:
        states, _ = task.random_scenes(120, seed=3)
        distance = np.linalg.norm(states[:, task.layout["ee_points"]][:, :3], axis=1)
        return float(np.sort(distance)[:30].mean())

    assert nearest_quarter(aimed) < 0.7 * nearest_quarter(small_task)


def test_scene_targets_must_be_a_box():
    for bad in (((0.5, 0.0, 0.3), (0.4, 0.1, 0.3)), ((0.0, 0.0), (1.0, 1.0)), ((0, 0, float("nan")), (1, 1, 1))):
        with pytest.raises(ValueError, match="scene_targets"):
            ReachTaskConfig(scene_targets=bad)
    for bad in (-0.01, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="scene_aim_spread"):
            ReachTaskConfig(scene_aim_spread=bad)


def test_the_image_policy_estimates_the_tool_relative_to_the_target(vision):
    policy = vision.algorithms["mdgps"].policy
    assert policy.network.kind == "visuomotor"
    assert "ee_points" not in policy.observed_state and policy.predicted_state == ("ee_points",)
    assert policy.scenes > 0 and policy.sstep.pretrain_iterations > 0
    assert vision.task.agent.world_points
