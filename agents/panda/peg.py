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

import functools
import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from agents.panda.agent import PandaAgentConfig, joint_centring_cost, joint_velocity_cost
from agents.panda.conditions import READY_QPOS
from agents.panda.model import TOOL_FRAME, build_panda_spec, urdf_joint_limits, urdf_torque_limits
from agents.rollout import EpisodeStarts, MujocoAgent, physics_from_spec
from agents.sensors import JointState, SitePoints, WorldSitePoints
from agents.panda.task import PandaTask, build_task, check_task_config
from gps.costs import EndEffectorCostConfig, WeightedSumCost
from gps.samples import SampleBatch
from gps.task import Metric

PEG_RADIUS = 0.0075  # metres
PEG_LENGTH = 0.12
PEG_START = 0.06  # where the peg leaves the hand, along the hand's z axis from the flange, metres
#: The peg's tracked points in the hand frame: the tip, and a point 8 cm up the axis, metres.
PEG_POINTS = (("peg_tip", (0.0, 0.0, PEG_START + PEG_LENGTH)), ("peg_upper", (0.0, 0.0, PEG_START + PEG_LENGTH - 0.08)))
#: Where the points are, relative to the hole's bottom, when the peg is fully inserted, metres.
INSERTED = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.08]])
HOLE_DEPTH = 0.05
HOLE_HALF_WIDTH = PEG_RADIUS + 0.004  # 4 mm of clearance each side
FRICTION = 0.3  # sliding friction of the peg and the blocks (MuJoCo takes the larger of the two)
WALL = 0.02  # thickness of the blocks around the bore
TABLE_TOP = 0.2  # height of the table's surface (the hole's bottom), metres
HOLE_BODY = "hole"


@dataclass(frozen=True)
class PegCondition:
    """One condition: the arm's joint angles at t = 0 (rad, at rest) and the hole's (x, y) on the table (m)."""

    initial_qpos: tuple[float, ...]
    hole: tuple[float, float]

    def __post_init__(self) -> None:
        for name, size in (("initial_qpos", 7), ("hole", 2)):
            value = tuple(float(v) for v in getattr(self, name))
            if len(value) != size or not all(math.isfinite(v) for v in value):
                raise ValueError(f"PegCondition.{name} must be {size} finite numbers, got {getattr(self, name)!r}")
            object.__setattr__(self, name, value)

    @property
    def hole_bottom(self) -> np.ndarray:
        """The bottom of the bore, world, (3,), metres."""
        return np.array([self.hole[0], self.hole[1], TABLE_TOP])


def peg_conditions(holes, starts) -> tuple[PegCondition, ...]:
    """Conditions whose arm starts at rest with the peg vertical, its tip at hole + start (x, y, z), metres.

    Args:
        holes: (x, y) of each hole on the table, metres.
        starts: per hole, the tip's start relative to the hole's bottom, metres.
    The joint angles come from damped least squares on the peg's two points from Franka's ready
    pose (pinocchio), solved once per process for each set of holes and starts.
    """
    return _peg_conditions(tuple(tuple(float(v) for v in hole) for hole in holes),
                           tuple(tuple(float(v) for v in start) for start in starts))


@functools.cache
def _peg_conditions(holes: tuple, starts: tuple) -> tuple[PegCondition, ...]:
    from agents.panda.kinematics import PandaKinematics

    kinematics = PandaKinematics(PEG_POINTS)
    conditions = []
    for hole, start in zip(holes, starts):
        q, residual = _peg_pose(kinematics, hole, start)
        if residual > 1e-4:
            raise ValueError(f"peg_conditions: no joint angles put the peg above hole {hole} (residual "
                             f"{residual:.3g} m)")
        conditions.append(PegCondition(tuple(q.tolist()), tuple(hole)))
    return tuple(conditions)


def _peg_pose(kinematics, hole, start) -> tuple[np.ndarray, float]:
    """Joint angles (7,) that put the peg vertical with its tip at hole + start, and the residual, m."""
    tip = np.array([hole[0], hole[1], TABLE_TOP]) + np.asarray(start, dtype=float)
    goal = np.stack([tip, tip + INSERTED[1]])  # vertical: the upper point straight above the tip
    q = np.array(READY_QPOS)
    for _ in range(200):  # Gauss-Newton with damping; a few dozen steps converge
        positions, J = kinematics.points_and_jacobian(q)
        error = (goal - positions).ravel()
        if np.linalg.norm(error) < 1e-6:
            break
        q = np.clip(q + J.T @ np.linalg.solve(J @ J.T + 1e-4 * np.eye(6), error),
                    kinematics.lower_limits, kinematics.upper_limits)
    return q, float(np.linalg.norm(error))


#: Tip start relative to the hole's bottom, metres: 14 cm straight above it (9 cm above the rim).
#: With the tip also 4–5 cm to the side, seed 0 brought only one or two of the four conditions to
#: 100 % success within 15 iterations.
_STARTS = ((0.0, 0.0, 0.14),) * 4
TRAINING_HOLES = ((0.45, -0.12), (0.45, 0.12), (0.6, -0.1), (0.6, 0.1))
TEST_HOLES = ((0.5, 0.0), (0.42, 0.0), (0.55, -0.16), (0.55, 0.16), (0.65, 0.0), (0.5, -0.07), (0.5, 0.07),
              (0.4, -0.18))


def default_peg_conditions() -> tuple[PegCondition, ...]:
    """The 4 training conditions: holes at the corners of a 15 × 24 cm patch of the table."""
    return peg_conditions(TRAINING_HOLES, _STARTS)


def default_peg_test_conditions() -> tuple[PegCondition, ...]:
    """8 held-out hole positions, each at least 3 cm from every training hole."""
    return peg_conditions(TEST_HOLES, [_STARTS[i % 4] for i in range(len(TEST_HOLES))])


@dataclass(frozen=True)
class PandaPegConfig(PandaAgentConfig):
    """The Panda of the peg task (see ``PandaAgentConfig`` for the rest).

    Args:
        conditions: initial arm configurations and hole positions.

    With ``world_points`` the peg points' world positions are the slice ``peg_points`` (6, m).
    """

    conditions: tuple[PegCondition, ...] = field(default_factory=default_peg_conditions)

    def __post_init__(self) -> None:
        if not isinstance(self.conditions, tuple) or not self.conditions:
            raise ValueError(f"PandaPegConfig.conditions must be a non-empty tuple, got {type(self.conditions).__name__}")
        for i, condition in enumerate(self.conditions):
            if not isinstance(condition, PegCondition):
                raise ValueError(f"PandaPegConfig.conditions[{i}] must be a PegCondition, got {type(condition).__name__}")
        super().__post_init__()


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
    return samples.state("ee_points")[:, -1, 0:3]


@dataclass(frozen=True)
class PegTaskConfig:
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
        check_task_config(self, ("action_weight", "joint_centring_weight", "joint_velocity_weight"))
        low, high = np.asarray(self.scene_holes, dtype=float) if np.shape(self.scene_holes) == (2, 2) else (None, None)
        if low is None or not (np.all(np.isfinite([low, high])) and np.all(low < high)):
            raise ValueError(f"scene_holes must be ((x_min, y_min), (x_max, y_max)) with min < max, metres; "
                             f"got {self.scene_holes!r}")

    def build(self, conditions: str = "train", episodes: int = 1, seed: int = 0,
              initial_joint_noise: float = 0.0) -> "PegTask":
        """The task on its training, held-out (``"test"``) or ``"all"`` conditions (see ``build_task``)."""
        return build_task(self, PegTask, conditions, episodes, seed, initial_joint_noise)


class PegTask(PandaTask):
    """The task protocol (``gps.task.Task``) for peg insertion; it plots the tip's paths and renders videos."""

    path_label = "peg tip"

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
            q, residual = _peg_pose(kinematics, hole, (radius * np.cos(angle), radius * np.sin(angle), height))
            if residual < 1e-4:
                q = np.clip(q + rng.normal(0.0, 0.02, 7), lower, upper)
                scenes.append(PegCondition(tuple(q.tolist()), tuple(hole.tolist())))
        return self.scene_observations(tuple(scenes))

    def plotted_paths(self, samples: SampleBatch, condition: int) -> np.ndarray:
        """World positions of the peg tip, (N, T, 3), metres."""
        return samples.state("ee_points")[..., 0:3] + self.plotted_goal(condition)

    def plotted_goal(self, condition: int) -> np.ndarray:
        """The hole's bottom, (3,), metres."""
        return self.agent.config.conditions[condition].hole_bottom
