"""The Panda peg insertion task: put a peg held in the hand into a hole on a table.

A cylindrical peg (1.5 cm across, 12 cm long) replaces the fingers, along the hand's axis. The
hole is a 5 cm deep square bore (2.3 cm across: 4 mm of clearance each side) between four blocks
on a mocap body standing on a fixed table; the peg collides with the blocks and the table, with
sliding friction 0.3. A condition is an initial arm configuration plus the hole's position
on the table.

State x (dX = 26): joint angles (7, rad), joint velocities (7, rad/s), two points of the peg
(its tip and a point 8 cm up its axis) minus where they are when the peg is fully inserted, i.e.
relative to the hole's bottom (6, metres, world frame), and their velocities (6, m/s). Action u
(dU = 7): joint torques (N·m) on top of gravity compensation, clipped to the URDF's limits.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import mujoco
import numpy as np

from agents.panda.agent import PandaAgentConfig, joint_centring_cost, joint_velocity_cost
from agents.panda.model import TOOL_FRAME, build_panda_spec, urdf_joint_limits, urdf_torque_limits
from agents.panda.peg_conditions import (INSERTED, PEG_LENGTH, PEG_POINTS, PEG_RADIUS, PEG_START, TABLE_TOP,
                                         PegCondition, default_peg_conditions, default_peg_test_conditions, peg_pose)
from agents.rollout import EpisodeStarts, MujocoAgent, physics_from_spec
from agents.sensors import JointState, SitePoints, WorldSitePoints, point_coordinates
from agents.panda.task import PandaTask, PandaTaskConfig
from gps.checks import require
from gps.costs import EndEffectorCostConfig, WeightedSumCost
from gps.samples import SampleBatch
from gps.task import Metric

HOLE_DEPTH = 0.05
HOLE_HALF_WIDTH = PEG_RADIUS + 0.004  # 4 mm of clearance each side
FRICTION = 0.3  # sliding friction of the peg and the blocks (MuJoCo takes the larger of the two)
WALL = 0.02  # thickness of the blocks around the bore
HOLE_BODY = "hole"
#: The peg tip's (x, y, z) within the ``ee_points`` slice (the first of ``PEG_POINTS``).
TIP = point_coordinates(0)


@dataclass(frozen=True)
class PandaPegConfig(PandaAgentConfig):
    """The Panda of the peg task (see ``PandaAgentConfig`` for the rest).

    Args:
        conditions: initial arm configurations and hole positions.

    With ``world_points`` the peg points' world positions are the slice ``peg_points`` (6, m).
    """

    conditions: tuple[PegCondition, ...] = field(default_factory=default_peg_conditions)


def add_peg_and_hole(spec: mujoco.MjSpec) -> None:
    """The peg on the tool frame, its tracked sites, the table and the hole's four blocks."""
    tool = spec.frame(TOOL_FRAME)
    tool.add_geom(name="peg", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[PEG_RADIUS, PEG_LENGTH / 2, 0],
                  pos=[0.0, 0.0, PEG_START + PEG_LENGTH / 2], mass=0.05, rgba=[0.2, 0.3, 0.8, 1.0],
                  contype=1, conaffinity=0, friction=[FRICTION, 0.005, 0.0001])
    for name, pos in PEG_POINTS:
        tool.add_site(name=name, pos=list(pos), size=[0.005, 0, 0], group=4)
    world = spec.worldbody
    world.add_geom(name="table", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.35, 0.4, 0.02],
                   pos=[0.5, 0.0, TABLE_TOP - 0.02], rgba=[0.55, 0.45, 0.35, 1.0], contype=0, conaffinity=1)
    hole = world.add_body(name=HOLE_BODY, mocap=True, pos=[0.5, 0.0, TABLE_TOP])
    w, z = HOLE_HALF_WIDTH, HOLE_DEPTH / 2
    blocks = (((w + WALL / 2, 0.0), (WALL / 2, w + WALL)), ((-(w + WALL / 2), 0.0), (WALL / 2, w + WALL)),
              ((0.0, w + WALL / 2), (w, WALL / 2)), ((0.0, -(w + WALL / 2)), (w, WALL / 2)))
    for i, ((x, y), (hx, hy)) in enumerate(blocks):
        hole.add_geom(name=f"hole_block{i}", type=mujoco.mjtGeom.mjGEOM_BOX, size=[hx, hy, z], pos=[x, y, z],
                      rgba=[0.1, 0.6, 0.2, 1.0], contype=0, conaffinity=1, friction=[FRICTION, 0.005, 0.0001])


class PandaPegAgent(MujocoAgent):
    """The peg scene on the generic MuJoCo rollout. ``torque_limits``: URDF effort limits, N·m, (7,)."""

    def __init__(self, config: PandaPegConfig | None = None) -> None:
        self.config = config if config is not None else PandaPegConfig()
        spec = build_panda_spec(self.config.scene(), gripper=False, name="panda_peg")
        add_peg_and_hole(spec)
        physics = physics_from_spec(spec)
        model = physics.model.ptr
        sites = [name for name, _ in PEG_POINTS]
        sensors = (JointState(model), SitePoints(model, sites, HOLE_BODY, "ee_points", "ee_point_vel", offsets=INSERTED))
        if self.config.world_points:
            sensors += (WorldSitePoints(model, sites, "peg_points"),)
        conditions = self.config.conditions
        starts = EpisodeStarts(qpos=np.array([c.initial_qpos for c in conditions]),
                               mocap_pos=np.array([c.hole_bottom for c in conditions])[:, None])
        self.torque_limits = urdf_torque_limits()
        super().__init__(physics, sensors, starts, self.config.rollout(), self.torque_limits)


def tip_position(samples: SampleBatch) -> np.ndarray:
    """The peg tip relative to the hole's bottom at the last step, (N, 3), metres."""
    return samples.state("ee_points")[:, -1, TIP]


class PegTask(PandaTask):
    """The task protocol (``gps.task.Task``) for peg insertion; it plots the tip's paths and renders videos."""

    path_label = "peg tip"
    plotted_point = ("ee_points", TIP)
    video_tables = ("table",)

    def __init__(self, config: PegTaskConfig) -> None:
        super().__init__(config, PandaPegAgent(config.agent))
        self.metric_specs = (
            Metric("tip_distance", "final distance of the peg tip to the hole's bottom", "m", "tip",
                   threshold=config.success_distance, log_scale=True),
            Metric("insertion_depth", "final insertion depth", "m", "depth"),
        )
        terms = self.arm_cost_terms()
        if config.joint_centring_weight > 0:
            terms.append((joint_centring_cost(config.joint_centring_weight), 1.0))
        if config.joint_velocity_weight > 0:
            terms.append((joint_velocity_cost(config.joint_velocity_weight), 1.0))
        self.cost = WeightedSumCost(terms=tuple(terms))

    def metrics(self, samples: SampleBatch) -> dict[str, np.ndarray]:
        """At the last step: ``tip_distance`` from the peg tip to the hole's bottom, and
        ``insertion_depth``, how far the tip is below the rim while inside the bore (0 outside), metres, (N,)."""
        tip = tip_position(samples)
        inside = np.all(np.abs(tip[:, :2]) < HOLE_HALF_WIDTH, axis=1)
        depth = np.where(inside, np.clip(HOLE_DEPTH - tip[:, 2], 0.0, HOLE_DEPTH), 0.0)
        return {"tip_distance": np.linalg.norm(tip, axis=1), "insertion_depth": depth}

    def success(self, samples: SampleBatch) -> np.ndarray:
        """The peg tip ends within ``success_distance`` of the hole's bottom (so inside the hole), bool (N,)."""
        return np.linalg.norm(tip_position(samples), axis=1) < self.config.success_distance

    def random_scenes(self, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
        """``n`` scenes (``gps.task.DrawsScenes``): the hole anywhere in ``scene_holes``, the arm at rest
        with the peg where insertions go — in four of five above the rim (tip 0.5–10 cm above it, up to
        3 cm to the side, the axis vertical), in one of five inside the bore — its joints then
        perturbed by N(0, 0.02²) rad.

        Returns:
            states (n, dX) (joint velocities 0) and camera images (n, 3, H, W) uint8, rendered as the
            rollouts' are (raises ValueError for a task without a camera).
        """
        if self.config.agent.camera is None:
            raise ValueError("random_scenes renders camera images; the task has no camera (set task.agent.camera)")
        from agents.panda.kinematics import PandaKinematics

        kinematics = PandaKinematics(PEG_POINTS)
        rng = np.random.default_rng(seed)
        low, high = np.asarray(self.config.scene_holes, dtype=float)
        lower, upper = urdf_joint_limits()
        scenes: list[PegCondition] = []
        while len(scenes) < n:  # a draw the arm cannot reach with the peg vertical is drawn again
            hole = rng.uniform(low, high)
            inside = rng.random() < 0.2
            radius, angle = (0.003 if inside else 0.03) * np.sqrt(rng.random()), rng.uniform(0.0, 2 * np.pi)
            height = rng.uniform(0.0, HOLE_DEPTH) if inside else rng.uniform(HOLE_DEPTH + 0.005, HOLE_DEPTH + 0.1)
            q, residual = peg_pose(kinematics, hole, (radius * np.cos(angle), radius * np.sin(angle), height))
            if residual < 1e-4:
                q = np.clip(q + rng.normal(0.0, 0.02, 7), lower, upper)
                scenes.append(PegCondition(tuple(q.tolist()), tuple(hole.tolist())))
        return self.scene_observations(tuple(scenes))

    def plotted_goal(self, condition: int) -> np.ndarray:
        """The hole's bottom, (3,), metres."""
        return self.agent.config.conditions[condition].hole_bottom


@dataclass(frozen=True)
class PegTaskConfig(PandaTaskConfig):
    """Insert the peg to the bottom of the hole.

    Args:
        agent: the simulated arm and its conditions.
        samples_per_condition: rollouts per condition per iteration.
        action_weight: joint i's torque weight is ``action_weight / torque_limit_i²`` (1/(N·m)²).
        ee_running, ee_final: the cost on the peg points' distance from their inserted positions,
            along the trajectory and at the last step.
        joint_centring_weight: w of 0.5 w Σ_i ((q_i − mid_i) / half-range_i)² per step
            (:func:`agents.panda.agent.joint_centring_cost`); 0 turns it off. The two peg points fix
            5 of the arm's 7 degrees of freedom, and without it the arm's posture drifts in the other
            two (rotation about the peg's axis, the elbow) while the peg is in the hole.
        joint_velocity_weight: w of 0.5 w Σ_i q̇_i² per step ((rad/s)⁻²); 0 turns it off. The peg
            points' cost sees no motion in that null space, and the fitted models, which do not know
            that the points follow from the joints, can promise that a fast swing of the arm there moves
            the points; at the end of the horizon nothing later pays for such a swing, and without this
            term the C-step learns one that lifts the peg out of the hole in the last few steps.
        test_conditions: held-out hole positions for ``gps eval``.
        success_distance: a sample succeeds when the tip ends closer than this to the hole's bottom, m.
        scene_holes: the rectangle of the table, ((x_min, y_min), (x_max, y_max)) in metres, where
            :meth:`PegTask.random_scenes` places the hole.
    """

    task_class: ClassVar[type] = PegTask
    non_negative_fields: ClassVar[tuple[str, ...]] = ("action_weight", "joint_centring_weight", "joint_velocity_weight")

    agent: PandaPegConfig = field(default_factory=PandaPegConfig)
    samples_per_condition: int = 5
    action_weight: float = 1.0
    ee_running: EndEffectorCostConfig = field(default_factory=lambda: EndEffectorCostConfig(
        l1=1.0, l2=10.0, alpha=1e-5, ramp="linear"))
    ee_final: EndEffectorCostConfig = field(default_factory=lambda: EndEffectorCostConfig(
        l1=1.0, l2=10.0, alpha=1e-5, ramp="final_only", final_weight=10.0, velocity_weight=1.0))
    joint_centring_weight: float = 0.0
    joint_velocity_weight: float = 0.0
    test_conditions: tuple[PegCondition, ...] = field(default_factory=default_peg_test_conditions)
    success_distance: float = 0.01
    scene_holes: tuple[tuple[float, float], tuple[float, float]] = ((0.33, -0.25), (0.72, 0.2))

    def __post_init__(self) -> None:
        super().__post_init__()
        low, high = self.scene_holes
        require(all(lo < hi for lo, hi in zip(low, high)),
                f"scene_holes must be ((x_min, y_min), (x_max, y_max)) with min < max, metres; got {self.scene_holes!r}")
