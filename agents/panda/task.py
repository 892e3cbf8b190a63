"""What every Panda task object shares: the protocol fields, the arm's cost terms, the initial
controller's guesses and video; a task module adds its metrics, success test and paths.

A task's config has ``agent`` (a :class:`agents.panda.agent.PandaAgentConfig` with ``conditions``),
``test_conditions``, ``samples_per_condition``, ``success_distance`` and the arm cost's fields
``action_weight``, ``ee_running`` and ``ee_final``.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import ClassVar

import numpy as np

from agents.camera import camera_id
from agents.panda.agent import JointSpaceGains, choose_conditions
from agents.panda.model import CAMERA
from agents.rollout import MujocoAgent
from gps.checks import non_negative, positive
from gps.config import Config
from gps.costs import ActionCost, ActionCostConfig, EndEffectorCost
from gps.plots import DEFAULT_PATH_VIEWS
from gps.samples import SampleBatch


def build_task(config, task_class: type, conditions: str, episodes: int, seed: int, initial_joint_noise: float):
    """``task_class`` on the config's training, held-out (``"test"``) or ``"all"`` conditions, each
    repeated ``episodes`` times (see :func:`agents.panda.agent.choose_conditions`)."""
    chosen = choose_conditions(config.agent.conditions, config.test_conditions, conditions, episodes, seed,
                               initial_joint_noise)
    if chosen == config.agent.conditions:
        return task_class(config)
    return task_class(dataclasses.replace(config, agent=dataclasses.replace(config.agent, conditions=chosen)))


class PandaTaskConfig(Config):
    """What every Panda task config shares: its checks and its ``build``. A subclass (a frozen
    dataclass with the fields the module docstring lists) names the task it builds in ``task_class``
    and its weights and margins that must be ≥ 0 in ``non_negative_fields``."""

    task_class: ClassVar[type]
    non_negative_fields: ClassVar[tuple[str, ...]] = ("action_weight",)

    def __post_init__(self) -> None:
        super().__post_init__()
        name = type(self).__name__
        positive(f"{name}.samples_per_condition", self.samples_per_condition)
        positive(f"{name}.success_distance", self.success_distance)
        for field in self.non_negative_fields:
            non_negative(f"{name}.{field}", getattr(self, field))

    def build(self, conditions: str = "train", episodes: int = 1, seed: int = 0,
              initial_joint_noise: float = 0.0):
        """The task on its training, held-out (``"test"``) or ``"all"`` conditions (see :func:`build_task`)."""
        return build_task(self, self.task_class, conditions, episodes, seed, initial_joint_noise)


class PandaTask:
    """The fields of the task protocol (``gps.task.Task``) every Panda task fills the same way.

    A task that plots paths (``gps.task.PlotsPaths``) names the plotted point in ``plotted_point``:
    a state slice of points relative to the condition's goal (``plotted_goal``), and the point's
    coordinates in it, and its plot's panels in ``path_views`` (top and side by default)."""

    plotted_point: ClassVar[tuple[str, slice]]
    path_views: ClassVar[tuple[tuple[str, str], ...]] = DEFAULT_PATH_VIEWS
    #: Box geoms of the scene that are table tops standing on the floor: a video draws their legs.
    video_tables: ClassVar[tuple[str, ...]] = ()

    def __init__(self, config, agent: MujocoAgent) -> None:
        self.config = config
        self.agent = agent
        self.layout = agent.layout
        self.samples_per_condition = config.samples_per_condition
        self.noise_smoothing = config.agent.noise_smoothing
        self.success_parameters = {"success_distance": config.success_distance}
        camera = config.agent.camera
        self.image_shape = None if camera is None else camera.image_shape
        self._gains = JointSpaceGains(config.agent.joint_armature)

    def torque_cost(self) -> ActionCost:
        """The torque cost: ``action_weight`` / torque limit² per joint."""
        weights = tuple(float(w) for w in self.config.action_weight / self.agent.torque_limits**2)
        return ActionCost(ActionCostConfig(weights=weights))

    def arm_cost_terms(self) -> list:
        """(cost, weight) pairs of the torque cost and the running and final end-effector costs; a
        task appends its own terms after them."""
        config = self.config
        return [(self.torque_cost(), 1.0), (EndEffectorCost(config.ee_running), 1.0),
                (EndEffectorCost(config.ee_final), 1.0)]

    def initial_state(self, condition: int) -> np.ndarray:
        return self.agent.initial_state(condition)

    def plotted_paths(self, samples: SampleBatch, condition: int) -> np.ndarray:
        """World positions of the plotted point (``plotted_point``) along each rollout, (N, T, 3), metres."""
        name, coordinates = self.plotted_point
        return samples.state(name)[..., coordinates] + self.plotted_goal(condition)

    def action_scale(self) -> np.ndarray:
        """Torque limits, N·m, (7,)."""
        return np.asarray(self.agent.torque_limits, dtype=np.float64)

    def action_gains(self, condition: int) -> np.ndarray:
        """Joint acceleration per unit torque at the condition's start, (7,) (``JointSpaceGains``)."""
        return self._gains(self.agent.config.conditions[condition].initial_qpos)

    def scene_observations(self, scenes: tuple) -> tuple[np.ndarray, np.ndarray]:
        """States (n, dX), at rest, and camera images (n, C, H, W) uint8, rendered as the rollouts' are,
        of ``scenes``: conditions of this task's kind (the objects and the arm where they put them).
        Raises ValueError for a task without a camera."""
        camera = self.config.agent.camera
        if camera is None:
            raise ValueError("random scenes are camera images; the task has no camera (set task.agent.camera)")
        agent = type(self.agent)(dataclasses.replace(self.config.agent, conditions=tuple(scenes)))
        states = np.stack([agent.initial_state(i) for i in range(len(scenes))])
        images = np.stack([agent.render(i, np.asarray(c.initial_qpos), camera.height, camera.width, camera.camera)
                           for i, c in enumerate(scenes)])
        return states, np.ascontiguousarray(images.transpose(0, 3, 1, 2))

    def check_video(self, camera: str | None, height: int = 240, width: int = 320) -> None:
        model = self.agent.physics.model.ptr
        camera_id(model, CAMERA if camera is None else camera)
        buffer = (model.vis.global_.offwidth, model.vis.global_.offheight)
        if width > buffer[0] or height > buffer[1]:
            raise ValueError(f"a {width}x{height} video exceeds the scene's offscreen buffer of "
                             f"{buffer[0]}x{buffer[1]} pixels")

    def write_video(self, batches: list[SampleBatch], conditions: list[int], path: Path,
                    camera: str | None = None, height: int = 240, width: int = 320,
                    captions: list | None = None, layout: str = "sequence") -> Path:
        """Render every rollout of ``batches`` offscreen (camera default ``workspace``) into one video
        (:func:`agents.panda.video.write_rollout_video`: captions, layout, posters)."""
        from agents.panda.video import write_rollout_video
        from agents.video import Caption
        captions = None if captions is None else [Caption(*c) for c in captions]
        return write_rollout_video(self.agent, batches, conditions, path, CAMERA if camera is None else camera,
                                   height, width, captions=captions, layout=layout, decorations=self.video_decoration)

    def video_decoration(self, condition: int):
        """The drawing-only additions of ``condition``'s video frames (:func:`agents.video_scene.decoration`):
        the floor grid, legs under the scene's table (``video_tables``) and the marked goals (``video_goals``)."""
        from agents.video_scene import Table, decoration

        model = self.agent.physics.model.ptr
        return decoration(self.video_goals(condition), [Table.from_geom(model, name) for name in self.video_tables])

    def video_goals(self, condition: int) -> list[tuple[tuple[float, ...], float]]:
        """The goals a video marks in ``condition``'s frames, ``(position (3,), radius)`` in metres; none here."""
        return []
