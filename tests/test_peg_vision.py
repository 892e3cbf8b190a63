"""experiments/peg_insert_vision: the hole is visible in the policy's camera image, the policy never
sees the peg points, and a shortened run trains the image policy and evaluates it on held-out holes."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import mujoco
import numpy as np
import pytest

from agents.camera import project_to_pixels
from agents.panda.model import CAMERA
from agents.panda.peg import HOLE_DEPTH, PandaPegAgent
from agents.rendering import RenderingUnavailableError
from gps.cli import main
from tests.run_records import metrics_without_seconds

EXPERIMENT = Path(__file__).resolve().parents[1] / "experiments" / "peg_insert_vision"


def green_mask(image_hwc: np.ndarray) -> np.ndarray:
    """Pixels of the hole's green blocks: green well above red and blue, (H, W) bool."""
    image = image_hwc.astype(int)
    return (image[..., 1] > image[..., 0] + 40) & (image[..., 1] > image[..., 2] + 40)


def _peg_conditions_literal(conditions) -> str:
    return json.dumps([{"initial_qpos": list(c.initial_qpos), "hole": list(c.hole)} for c in conditions])


@pytest.fixture(scope="module")
def vision():
    import hyperparams.peg_insert_vision as vision

    return vision


def test_the_policy_sees_the_image_and_the_joints_only(vision):
    policy = vision.algorithms["mdgps"].policy
    assert policy.network.kind == "visuomotor"
    # The joints and what the arm's kinematics makes of them (the peg points' world positions and
    # velocities); the hole-relative peg points, the task's ``ee_points``, only through the image.
    assert policy.observed_state == ("joint_pos", "joint_vel", "ee_point_vel", "peg_points")
    assert vision.task.agent.world_points
    assert vision.task.agent.camera is not None and vision.task.agent.camera.image_shape == (3, 48, 48)
    train = np.array([c.hole for c in vision.task.agent.conditions])
    test = np.array([c.hole for c in vision.task.test_conditions])
    # 8 holes, each from its start and from perturbed ones; 8 held-out holes.
    per_hole = len(train) // 8
    assert per_hole >= 2 and len(train) == 8 * per_hole and len(np.unique(train, axis=0)) == 8 and len(test) == 8
    starts = np.array([c.initial_qpos for c in vision.task.agent.conditions]).reshape(8, per_hole, 7)
    assert 0.0 < np.abs(starts[:, 1:] - starts[:, :1]).max() < 0.1
    assert np.linalg.norm(test[:, None] - train[None], axis=-1).min() >= 0.03


def test_every_hole_is_visible_where_it_projects_and_nothing_else_is_green(vision):
    """At the policy's 48×48, each training and held-out hole is a patch of green pixels centred on
    the projection of the bore's rim, uncovered by the arm at the start; hiding the blocks leaves no
    green pixel, so the patch is the only thing that shows where the hole is."""
    camera = vision.task.agent.camera
    conditions = vision.task.agent.conditions + vision.task.test_conditions
    try:
        agent = PandaPegAgent(dataclasses.replace(vision.task.agent, conditions=conditions))
    except RenderingUnavailableError as error:
        pytest.skip(f"no OpenGL backend: {error}")
    model = agent.physics.model.ptr
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    for c, condition in enumerate(conditions):
        image = agent.render_frames(agent.initial_state(c)[None], c, height=camera.height, width=camera.width)[0]
        mask = green_mask(image)
        assert mask.sum() >= 8, f"condition {c}: only {mask.sum()} green pixels"
        rows, columns = np.nonzero(mask)
        centroid = np.array([columns.mean(), rows.mean()]) + 0.5
        rim = project_to_pixels(model, data, CAMERA, condition.hole_bottom + [0.0, 0.0, HOLE_DEPTH],
                                camera.height, camera.width)
        assert np.linalg.norm(centroid - rim) < 1.5, f"condition {c}: centroid {centroid}, rim at {rim}"
    blocks = [i for i in range(model.ngeom) if (mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, i) or "")
              .startswith("hole_block")]
    assert len(blocks) == 4
    saved = model.geom_rgba[blocks].copy()
    try:
        model.geom_rgba[blocks, 3] = 0.0
        image = agent.render_frames(agent.initial_state(0)[None], 0, height=camera.height, width=camera.width)[0]
        assert green_mask(image).sum() == 0
    finally:
        model.geom_rgba[blocks] = saved


def test_the_policy_estimates_the_peg_points_from_random_scenes(vision):
    policy = vision.algorithms["mdgps"].policy
    assert policy.predicted_state == ("ee_points",) and policy.scenes > 0


def test_random_scenes_are_reproducible_and_drawn_like_the_rollouts_images(vision):
    """Scenes from one seed are identical; another seed draws others; each scene's state is the
    state of its arm pose over its hole, and its image is what the rollout camera sees there."""
    small = dataclasses.replace(vision.task, agent=dataclasses.replace(
        vision.task.agent, T=2, conditions=vision.task.agent.conditions[:1],
        camera=dataclasses.replace(vision.task.agent.camera, height=32, width=32)))
    try:
        task = small.build()
        states, images = task.random_scenes(6, seed=3)
    except RenderingUnavailableError as error:
        pytest.skip(f"no OpenGL backend: {error}")
    assert states.shape == (6, task.agent.dX) and images.shape == (6, 3, 32, 32) and images.dtype == np.uint8
    again, again_images = task.random_scenes(6, seed=3)
    np.testing.assert_array_equal(again, states)
    np.testing.assert_array_equal(again_images, images)
    assert not np.array_equal(task.random_scenes(6, seed=4)[0], states)
    layout = task.layout
    np.testing.assert_array_equal(states[:, layout["joint_vel"]], 0.0)
    tips = states[:, layout["ee_points"]][:, :3]
    # Up to 3 cm to the side and 15 cm up, then moved by the joint perturbation (a few cm at most).
    assert np.all(np.linalg.norm(tips[:, :2], axis=1) < 0.08) and np.all((tips[:, 2] > -0.03) & (tips[:, 2] < 0.2))
    # The rollout camera's first image of a condition is the scene image of the same pose and hole.
    from gps.controllers.linear_gaussian import LinearGaussianController

    dX, dU = task.agent.dX, task.agent.dU
    still = LinearGaussianController.from_covariance(np.zeros((2, dU, dX)), np.zeros((2, dU)),
                                                     np.broadcast_to(np.eye(dU), (2, dU, dU)))
    batch = task.agent.sample(still, 0, np.zeros((1, 2, dU)))
    condition = small.agent.conditions[0]
    scene = dataclasses.replace(small, agent=dataclasses.replace(small.agent, conditions=(condition,))).build()
    rendered = scene.agent.render(0, np.asarray(condition.initial_qpos), 32, 32).transpose(2, 0, 1)
    np.testing.assert_array_equal(batch.images[0, 0], rendered)


def test_a_short_vision_run_trains_and_is_evaluated_on_held_out_holes(vision, tmp_path):
    """experiments/peg_insert_vision, shortened (2 of its 8 holes, 20 steps, 32×32 images, 20 S-step
    gradient steps): it checks that the image policy trains, is evaluated and records the peg's
    metrics, not that it succeeds."""
    run_dir = tmp_path / "run"
    overrides = [f"task.agent.conditions={_peg_conditions_literal(vision.task.agent.conditions[:2])}",
                 f"task.test_conditions={_peg_conditions_literal(vision.task.test_conditions[:2])}",
                 "task.agent.T=20", "task.agent.camera.height=32", "task.agent.camera.width=32",
                 "task.samples_per_condition=2", "algorithm.policy.sstep.iterations=20",
                 "algorithm.policy.sstep.batch_size=32", "algorithm.policy.scenes=16",
                 "algorithm.policy.sstep.pretrain_iterations=5"]
    args = ["--quiet", "run", str(EXPERIMENT), "--iterations", "1", "--out", str(run_dir)]
    for override in overrides:
        args += ["--set", override]
    assert main(args) == 0
    config = json.loads((run_dir / "config.json").read_text())
    assert "visuomotor" in json.dumps(config)
    record = json.loads((run_dir / "metrics.jsonl").read_text().splitlines()[0])
    for key in ("policy_tip_distance", "policy_insertion_depth", "policy_success_rate", "policy_cost"):
        assert len(record[key]) == 2, key
    assert np.isfinite(record["policy_loss"]) and np.all(np.isfinite(record["kl_policy"]))
    assert np.isfinite(record["policy_prediction_rms"])
    assert main(["--quiet", "eval", str(run_dir), "--conditions", "test", "--episodes", "1"]) == 0
    evaluation = json.loads((run_dir / "eval.json").read_text())
    assert evaluation["conditions"] == "test" and len(evaluation["per_condition"]) == 2
    assert 0.0 <= evaluation["overall"]["success_rate"] <= 1.0


def test_an_interrupted_vision_run_resumes_bit_identically(vision, tmp_path):
    """The scenes are drawn again from the run's seed on resume and the estimate is not pretrained
    again: a run stopped after one iteration and resumed matches the uninterrupted one exactly."""
    overrides = [f"task.agent.conditions={_peg_conditions_literal(vision.task.agent.conditions[:2])}",
                 "task.agent.T=10", "task.agent.camera.height=24", "task.agent.camera.width=24",
                 "task.samples_per_condition=2", "algorithm.policy.sstep.iterations=10",
                 "algorithm.policy.sstep.batch_size=16", "algorithm.policy.scenes=8",
                 "algorithm.policy.sstep.pretrain_iterations=3"]
    sets = [arg for override in overrides for arg in ("--set", override)]
    straight, resumed = tmp_path / "straight", tmp_path / "resumed"
    try:
        assert main(["--quiet", "run", str(EXPERIMENT), "--iterations", "3", "--out", str(straight), *sets]) == 0
    except RenderingUnavailableError as error:
        pytest.skip(f"no OpenGL backend: {error}")
    assert main(["--quiet", "run", str(EXPERIMENT), "--iterations", "1", "--out", str(resumed), *sets]) == 0
    assert main(["--quiet", "resume", str(resumed), "--iterations", "3"]) == 0

    assert metrics_without_seconds(resumed) == metrics_without_seconds(straight)
    assert all("policy_prediction_rms" in record for record in metrics_without_seconds(straight))
    policy = "checkpoints/iteration_0002/policy.safetensors"
    assert (straight / policy).read_bytes() == (resumed / policy).read_bytes()
