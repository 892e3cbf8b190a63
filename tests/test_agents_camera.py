"""Camera images of the Panda reach: the renderer, images in rollouts, video frames and files."""

import dataclasses
import os

import mujoco
import numpy as np
import pytest

from agents.panda import PandaReachAgent, PandaReachConfig, default_reach_conditions, default_test_conditions
from agents.camera import CameraConfig, CameraRenderer, project_to_pixels
from agents.panda.model import CAMERA
from agents.panda.target import TARGET_RADIUS
from agents.video import write_video
from agents.rendering import RenderingUnavailableError
from gps.noise import make_noise

T = 6


class RecordingPolicy:
    """Zero-mean noise policy that keeps copies of what it was given."""

    def __init__(self):
        self.calls = []

    def act(self, t, x, noise, observation=None):
        self.calls.append((t, x.copy(), None if observation is None else
                           {key: value.copy() for key, value in observation.items()}))
        return 5.0 * noise


class StatePolicy:
    """A policy that does not accept an observation: the camera-less path must not pass one."""

    def act(self, t, x, noise):
        return np.zeros(7)


def red_mask(image_hwc):
    """Pixels of the pure-red target: strong red, little green and blue, (H, W) bool."""
    image = image_hwc.astype(int)
    return (image[..., 0] > 120) & (image[..., 1] < 60) & (image[..., 2] < 60)


@pytest.fixture(scope="module")
def agent():
    conditions = default_reach_conditions() + default_test_conditions(8)
    try:
        return PandaReachAgent(PandaReachConfig(T=T, conditions=conditions, camera=CameraConfig()))
    except RenderingUnavailableError as error:
        pytest.skip(f"no OpenGL backend: {error}")


def test_camera_config_validation_names_the_field():
    for field, value in (("height", 0), ("width", 2.5), ("width", True), ("camera", "")):
        with pytest.raises(ValueError, match=field):
            dataclasses.replace(CameraConfig(), **{field: value})
    assert CameraConfig(32, 48).image_shape == (3, 32, 48)
    with pytest.raises(ValueError, match="camera"):
        PandaReachConfig(camera="workspace")


def test_unknown_camera_is_a_value_error_listing_the_cameras(agent):
    with pytest.raises(ValueError, match=r"'overhead'.*\['workspace'\]"):
        CameraRenderer(agent.physics.model.ptr, CameraConfig(camera="overhead"))
    with pytest.raises(ValueError, match=r"'overhead'.*workspace"):
        PandaReachAgent(PandaReachConfig(T=T, camera=CameraConfig(camera="overhead")))
    with pytest.raises(ValueError, match=r"'overhead'"):
        agent.render_frames(np.zeros((2, agent.dX)), 0, camera="overhead")


def test_images_are_stored_channels_first_and_given_to_the_policy(agent):
    noise = make_noise(np.random.default_rng(0), 2, T, agent.dU, 1.5)
    policy = RecordingPolicy()
    batch = agent.sample(policy, 1, noise)
    assert batch.images.shape == (2, T, 3, 64, 64) and batch.images.dtype == np.uint8
    assert len(policy.calls) == 2 * T
    for call, (t, x, observation) in enumerate(policy.calls):
        n = call // T
        assert t == call % T
        np.testing.assert_array_equal(x, batch.X[n, t])
        assert set(observation) == {"image", "state"}
        assert observation["image"].shape == (3, 64, 64) and observation["image"].dtype == np.uint8
        assert observation["state"].shape == (14,) and observation["state"].dtype == np.float64
        np.testing.assert_array_equal(observation["image"], batch.images[n, t])
        np.testing.assert_array_equal(observation["state"], batch.X[n, t, 0:14])
    # The image shows the state the action responds to: frame 0 is the initial pose.
    x0_frame = agent.render_frames(batch.X[0, :1], 1, height=64, width=64)[0]
    np.testing.assert_array_equal(batch.images[0, 0].transpose(1, 2, 0), x0_frame)
    # The arm moves under the noise, so later frames differ.
    assert not np.array_equal(batch.images[0, 0], batch.images[0, -1])


def test_images_are_deterministic(agent):
    noise = make_noise(np.random.default_rng(3), 2, T, agent.dU, 1.5)
    a = agent.sample(RecordingPolicy(), 0, noise)
    b = agent.sample(RecordingPolicy(), 0, noise)
    np.testing.assert_array_equal(a.images, b.images)
    np.testing.assert_array_equal(a.X, b.X)


def test_without_a_camera_no_observation_and_no_images():
    agent = PandaReachAgent(PandaReachConfig(T=T))
    assert agent.camera_renderer is None
    batch = agent.sample(StatePolicy(), 0, np.zeros((1, T, 7)))
    assert batch.images is None


def test_target_is_visible_where_it_projects_and_moves_between_conditions(agent):
    model = agent.physics.model.ptr
    data = mujoco.MjData(model)
    centroids = []
    for c, condition in enumerate(agent.config.conditions):
        image = agent.render_frames(agent.initial_state(c)[None], c, height=64, width=64)[0]
        mask = red_mask(image)
        assert mask.sum() >= 6, f"condition {c}: only {mask.sum()} red pixels"
        rows, columns = np.nonzero(mask)
        centroid = np.array([columns.mean(), rows.mean()]) + 0.5  # pixel centres
        mujoco.mj_forward(model, data)
        expected = project_to_pixels(model, data, CAMERA, np.array(condition.target), 64, 64)
        assert np.all((expected > 2) & (expected < 62)), f"condition {c}: target at {expected} is near the edge"
        # Quantisation to whole pixels moves the centroid by a fraction of a pixel.
        assert np.linalg.norm(centroid - expected) < 1.0, f"condition {c}: centroid {centroid}, projection {expected}"
        centroids.append(centroid)
    centroids = np.array(centroids)
    separation = np.linalg.norm(centroids[:, None] - centroids[None], axis=-1)
    assert separation[~np.eye(len(centroids), dtype=bool)].min() > 1.0


def test_target_covers_several_pixels_and_nothing_else_is_red(agent):
    q0 = np.array(agent.config.conditions[0].initial_qpos)
    image = agent.render(0, q0, 64, 64)
    assert 6 <= red_mask(image).sum() <= 60
    # Hide the target: no red pixels remain (the arm, floor and sky are not red).
    model = agent.physics.model.ptr
    material = model.geom_matid[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "target")]
    saved = model.mat_rgba[material].copy()
    try:
        model.mat_rgba[material, 3] = 0.0  # fully transparent
        assert red_mask(agent.render(0, q0, 64, 64)).sum() == 0
    finally:
        model.mat_rgba[material] = saved
    assert TARGET_RADIUS >= 0.03


def test_render_frames_shapes(agent):
    noise = make_noise(np.random.default_rng(1), 2, T, agent.dU, 1.5)
    batch = agent.sample(RecordingPolicy(), 2, noise)
    frames = agent.render_frames(batch.X, 2, height=48, width=80)
    assert frames.shape == (2, T, 48, 80, 3) and frames.dtype == np.uint8
    one = agent.render_frames(batch.X[1], 2, height=48, width=80)
    np.testing.assert_array_equal(one, frames[1])
    # Replaying at the policy's resolution reproduces the rollout's images.
    np.testing.assert_array_equal(agent.render_frames(batch.X, 2, 64, 64), batch.images.transpose(0, 1, 3, 4, 2))
    with pytest.raises(ValueError, match="X must be"):
        agent.render_frames(batch.X[..., :10], 2)


def _moving_square_frames(n=5, height=24, width=32):
    frames = np.full((n, height, width, 3), 40, dtype=np.uint8)
    for i in range(n):
        frames[i, 4:12, 2 + 5 * i:10 + 5 * i] = (255, 0, 0)
    return frames


@pytest.mark.parametrize("extension", [".gif", ".mp4"])
def test_write_video_is_readable_with_the_right_frame_count(tmp_path, extension):
    import imageio.v3 as iio

    if extension == ".mp4":
        pytest.importorskip("imageio_ffmpeg", reason="mp4 needs imageio-ffmpeg")
    frames = _moving_square_frames()
    path = write_video(frames, tmp_path / f"clip{extension}", fps=10.0)
    assert path.exists() and [p.name for p in tmp_path.iterdir()] == [path.name]  # no temporary left behind
    umask = os.umask(0)
    os.umask(umask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~umask  # the mode of every other output, not mkstemp's 0o600
    read = iio.imread(path, index=None)
    assert read.shape[0] == len(frames) and read.shape[1:3] == frames.shape[1:3]
    if extension == ".gif":
        np.testing.assert_array_equal(read[..., :3], frames)  # few colours: GIF is lossless here
    else:
        assert np.abs(read.astype(int) - frames).mean() < 10  # lossy


def test_write_video_rejects_bad_input(tmp_path):
    with pytest.raises(ValueError, match=r"\.gif, \.mp4"):
        write_video(_moving_square_frames(), tmp_path / "clip.avi", fps=10.0)
    with pytest.raises(ValueError, match="uint8"):
        write_video(np.zeros((3, 8, 8, 3)), tmp_path / "clip.gif", fps=10.0)
    with pytest.raises(ValueError, match="fps"):
        write_video(_moving_square_frames(), tmp_path / "clip.gif", fps=0.0)
    assert list(tmp_path.iterdir()) == []


def test_the_camera_pose_is_part_of_the_agent_config(agent):
    """camera_pos/lookat/fovy place the workspace camera: the defaults are the scene's, another pose
    draws another picture, and a malformed pose is an error that names the field."""
    config = agent.config
    assert config.scene().camera_pos == config.camera_pos
    moved = PandaReachAgent(dataclasses.replace(config, camera_pos=(0.9, -0.4, 0.8), camera_lookat=(0.5, 0.0, 0.2),
                                                camera_fovy=40.0))
    qpos = np.asarray(config.conditions[0].initial_qpos)
    assert not np.array_equal(moved.render(0, qpos, 32, 32), agent.render(0, qpos, 32, 32))
    for field, value in (("camera_pos", (1.0, 0.0)), ("camera_lookat", (0.0, float("nan"), 0.0))):
        with pytest.raises(ValueError, match=field):
            dataclasses.replace(config, **{field: value})
    with pytest.raises(ValueError, match="camera_fovy"):
        dataclasses.replace(config, camera_fovy=200.0)


def test_video_decorations_draw_on_the_frames_only(agent):
    """The floor grid and a goal sphere change a video frame, not the model or the policy's image."""
    from agents.video_scene import decoration

    x = np.zeros((1, agent.dX))
    x[0, :7] = default_reach_conditions()[0].initial_qpos
    plain = agent.render_frames(x, 0, height=120, width=160)
    target = default_reach_conditions()[0].target
    decorated = agent.render_frames(x, 0, height=120, width=160, decorate=decoration([(target, 0.05)]))
    changed = np.any(plain != decorated, axis=-1)
    assert changed.mean() > 0.02  # the grid covers the floor
    ngeom = agent.physics.model.ptr.ngeom
    agent.start_episode(0)
    image = agent.camera_renderer.render(agent.physics.data.ptr).copy()
    agent.render_frames(x, 0, height=120, width=160, decorate=decoration([(target, 0.05)]))
    agent.start_episode(0)
    assert agent.physics.model.ptr.ngeom == ngeom
    np.testing.assert_array_equal(agent.camera_renderer.render(agent.physics.data.ptr), image)


@pytest.mark.parametrize("kind", ["peg", "push"])
def test_table_tasks_videos_stand_the_table_on_the_floor_in_the_frames_only(kind):
    """Peg and push frames draw legs under the table (and push its goal's success radius) into the
    render scene only: the model and the policy's camera image stay as they are."""
    from agents.panda.peg import PandaPegConfig, PegTaskConfig
    from agents.panda.push import PandaPushConfig, PushTaskConfig
    from agents.video_scene import Table, decoration

    camera = CameraConfig(height=48, width=64)
    task = (PegTaskConfig(agent=PandaPegConfig(T=5, camera=camera)) if kind == "peg"
            else PushTaskConfig(agent=PandaPushConfig(T=5, camera=camera))).build()
    agent = task.agent
    model = agent.physics.model.ptr
    table = Table.from_geom(model, "table")
    assert table.centre[2] - table.half_size[2] > 0.1  # a top well above the floor: it needs legs
    x = task.initial_state(0)[None]
    grid_only = agent.render_frames(x, 0, height=120, width=160, decorate=decoration())
    goals_only = agent.render_frames(x, 0, height=120, width=160, decorate=decoration(task.video_goals(0)))
    agent.start_episode(0)
    ngeom, image = model.ngeom, agent.camera_renderer.render(agent.physics.data.ptr).copy()
    decorated = agent.render_frames(x, 0, height=120, width=160, decorate=task.video_decoration(0))
    grounded = np.any(decorated != goals_only, axis=-1)
    assert grounded.mean() > 0.002  # the legs and the shadow show below the table's near edges
    # ... where the lit floor and its white grid were: they are darker there.
    assert decorated[grounded].astype(float).sum(axis=-1).mean() < \
        0.8 * goals_only[grounded].astype(float).sum(axis=-1).mean()
    goal_marked = np.any(goals_only != grid_only, axis=-1).mean()
    assert (goal_marked > 0.0005) if kind == "push" else goal_marked == 0.0  # the peg's goal is inside the hole
    agent.start_episode(0)
    assert model.ngeom == ngeom
    np.testing.assert_array_equal(agent.camera_renderer.render(agent.physics.data.ptr), image)
    with pytest.raises(ValueError, match="box geom of the world body"):
        Table.from_geom(model, "block" if kind == "push" else "peg")
