"""The Panda block-pushing task: push a block across a table to a goal with a rod held in the hand.

A pusher (a capsule, 1 cm in radius, its tip's sphere 17 cm out of the flange) replaces the fingers,
along the hand's axis. The block is a 5 cm cube of 0.4 kg on a free joint, standing on a fixed table;
block, table and pusher slide with friction 0.4 (MuJoCo takes the larger of a pair's two). The goal
is a mocap body (a flat green disc on the table, as wide as the success radius) that nothing touches.
A condition is an initial arm configuration (at rest, the pusher vertical, its tip at the block's
centre height 3 cm behind the block, on the far side from the goal), the block's start (x, y) and the
goal's (x, y) on the table.

State x (dX = 32): joint angles (7, rad), joint velocities (7, rad/s), the pusher's tip minus the
block's centre (3, m, world frame) and its velocity (3, m/s), the block's centre and the centre of
its +x face minus the goal (6, m; the second point gives the block's yaw) and their velocities (6,
m/s). The block's own coordinates (its free joint's 7 of qpos, 6 of qvel) are not in x: the
fitted dynamics see the block only through its points. Action u (dU = 7): joint torques (N·m) on top
of gravity compensation, clipped to the URDF's limits.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import mujoco
import numpy as np

from agents.panda.agent import PandaAgentConfig, joint_velocity_cost
from agents.panda.model import ARM_JOINTS, build_panda_spec, urdf_torque_limits
from agents.panda.push_conditions import (PUSHER_POINTS, PushCondition, default_push_conditions,
                                          default_push_test_conditions)
from agents.panda.push_scene import (BLOCK_MASS, BLOCK_SITES, FRICTION, GOAL_BODY, add_pusher_block_and_goal,
                                     free_joint_qpos)
from agents.panda.task import PandaTask, PandaTaskConfig
from agents.rollout import EpisodeStarts, MujocoAgent, physics_from_spec
from agents.sensors import NamedJointState, RelativeSitePoints, point_coordinates
from gps.checks import condition_index, positive, require
from gps.costs import StateCost, StateCostConfig, WeightedSumCost
from gps.samples import SampleBatch
from gps.task import Metric

#: The block centre's (x, y, z) within the ``block_points`` slice (the first of ``BLOCK_SITES``).
BLOCK_CENTRE = point_coordinates(0)


@dataclass(frozen=True)
class PandaPushConfig(PandaAgentConfig):
    """The Panda of the push task (see ``PandaAgentConfig`` for the rest).

    Args:
        conditions: initial arm configurations, block starts and goals.
        block_mass: kg.
        friction: sliding friction of the pusher, the block and the table.
    """

    conditions: tuple[PushCondition, ...] = field(default_factory=default_push_conditions)
    block_mass: float = BLOCK_MASS
    friction: float = FRICTION

    def __post_init__(self) -> None:
        super().__post_init__()
        positive("PandaPushConfig.block_mass", self.block_mass)
        positive("PandaPushConfig.friction", self.friction)


class PandaPushAgent(MujocoAgent):
    """The push scene on the generic MuJoCo rollout. ``torque_limits``: URDF effort limits, N·m, (7,)."""

    def __init__(self, config: PandaPushConfig | None = None) -> None:
        self.config = config if config is not None else PandaPushConfig()
        spec = build_panda_spec(self.config.scene(), gripper=False, name="panda_push")
        add_pusher_block_and_goal(spec, self.config.block_mass, self.config.friction)
        physics = physics_from_spec(spec)
        model = physics.model.ptr
        block_joint = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "block")
        if (model.nq, model.nv, model.nu, model.jnt_qposadr[block_joint]) != (14, 13, 7, 7):
            raise RuntimeError(f"the push scene must have nq = 14, nv = 13, nu = 7 with the block's free joint "
                               f"after the arm's, got {model.nq}, {model.nv}, {model.nu}")
        sensors = (NamedJointState(model, ARM_JOINTS),
                   RelativeSitePoints(model, [PUSHER_POINTS[0][0]], BLOCK_SITES[0][0], "pusher_points",
                                      "pusher_point_vel"),
                   RelativeSitePoints(model, [name for name, _ in BLOCK_SITES], GOAL_BODY, "block_points",
                                      "block_point_vel"))
        conditions = self.config.conditions
        starts = EpisodeStarts(qpos=np.array([c.qpos for c in conditions]),
                               mocap_pos=np.array([c.goal_position for c in conditions])[:, None])
        self.torque_limits = urdf_torque_limits()
        super().__init__(physics, sensors, starts, self.config.rollout(), self.torque_limits)
        self._block_points = self.layout["block_points"]
        self._block_position, self._block_orientation = free_joint_qpos(model, "block")

    def replay_qpos(self, X: np.ndarray, condition: int) -> np.ndarray:
        """The arm's angles and the block where its points put it (upright, at its tracked yaw), (F, 14)."""
        qpos = super().replay_qpos(X, condition)
        points = X[:, self._block_points].reshape(-1, 2, 3) + self.starts.mocap_pos[condition, 0]
        face = points[:, 1] - points[:, 0]
        yaw = np.arctan2(face[:, 1], face[:, 0])
        qpos[:, self._block_position] = points[:, 0]
        qpos[:, self._block_orientation] = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], axis=1)
        return qpos

    def condition_info(self, condition: int) -> dict:
        """JSON-ready description of a condition: ``initial_qpos`` (7, rad), ``block`` and ``goal`` (2, m)."""
        condition_index(condition, self.n_conditions)
        c = self.config.conditions[condition]
        return {"initial_qpos": list(c.initial_qpos), "block": list(c.block), "goal": list(c.goal)}


def block_offset(samples: SampleBatch) -> np.ndarray:
    """The block's centre minus the goal at the last step, (N, 3), metres."""
    return samples.state("block_points")[:, -1, BLOCK_CENTRE]


def _pusher_cost() -> StateCostConfig:
    return StateCostConfig(slice_name="pusher_points", target=(0.0,) * 3, l1=0.5, l2=5.0, alpha=1e-5,
                           ramp="constant")


def _block_cost() -> StateCostConfig:
    return StateCostConfig(slice_name="block_points", target=(0.0,) * 6, weights=(1.0,) * 3 + (0.0,) * 3,
                           l1=2.0, l2=20.0, alpha=1e-5, ramp="quadratic", final_weight=10.0)


class PushTask(PandaTask):
    """The task protocol (``gps.task.Task``) for block pushing; it plots the block's paths and renders videos."""

    path_label = "block centre"
    plotted_point = ("block_points", BLOCK_CENTRE)
    video_tables = ("table",)
    # The block slides on the table (its z is constant): seen from above, and its distance to the goal over time.
    path_views = (("x", "y"), ("time", "distance"))

    def __init__(self, config: PushTaskConfig) -> None:
        super().__init__(config, PandaPushAgent(config.agent))
        self.metric_specs = (
            Metric("block_distance", "final distance of the block's centre to the goal", "m", "block",
                   threshold=config.success_distance, log_scale=True),
            Metric("pusher_distance", "final distance of the pusher's tip to the block's centre", "m", "pusher"),
        )
        terms = [(self.torque_cost(), 1.0), (StateCost(config.pusher_cost), 1.0),
                 (StateCost(config.block_cost), 1.0)]
        if config.joint_velocity_weight > 0:
            terms.append((joint_velocity_cost(config.joint_velocity_weight), 1.0))
        self.cost = WeightedSumCost(terms=tuple(terms))

    def metrics(self, samples: SampleBatch) -> dict[str, np.ndarray]:
        """At the last step: ``block_distance`` from the block's centre to the goal and ``pusher_distance``
        from the pusher's tip to the block's centre, metres, (N,)."""
        return {"block_distance": np.linalg.norm(block_offset(samples), axis=1),
                "pusher_distance": np.linalg.norm(samples.state("pusher_points")[:, -1], axis=1)}

    def success(self, samples: SampleBatch) -> np.ndarray:
        """The block's centre ends within ``success_distance`` of the goal, bool (N,)."""
        return np.linalg.norm(block_offset(samples), axis=1) < self.config.success_distance

    def plotted_goal(self, condition: int) -> np.ndarray:
        """The goal, (3,), metres."""
        return self.agent.config.conditions[condition].goal_position

    def video_goals(self, condition: int) -> list[tuple[tuple[float, ...], float]]:
        """The sphere of ``success_distance`` around where the block's centre should end."""
        return [(tuple(self.plotted_goal(condition)), self.config.success_distance)]


@dataclass(frozen=True)
class PushTaskConfig(PandaTaskConfig):
    """Push the block to the goal.

    Args:
        agent: the simulated arm, block and conditions.
        samples_per_condition: rollouts per condition per iteration.
        action_weight: joint i's torque weight is ``action_weight / torque_limit_i²`` (1/(N·m)²).
        pusher_cost: a cost on the ``pusher_points`` slice (the tip minus the block's centre, m): it
            keeps the tip at the block (it cannot reach the centre: the cost's floor is at contact).
        block_cost: a cost on the ``block_points`` slice (the block's points minus the goal, m; the
            default weighs the centre only), heavier and ramped up to the end.
        joint_velocity_weight: w of 0.5 w Σ_i q̇_i² per step ((rad/s)⁻²); 0 turns it off. The pusher's
            point fixes 3 of the arm's 7 degrees of freedom; this damps the others.
        test_conditions: held-out pushes for ``gps eval``.
        success_distance: a sample succeeds when the block's centre ends closer than this to the goal, m.
    """

    task_class: ClassVar[type] = PushTask
    non_negative_fields: ClassVar[tuple[str, ...]] = ("action_weight", "joint_velocity_weight")

    agent: PandaPushConfig = field(default_factory=PandaPushConfig)
    samples_per_condition: int = 5
    action_weight: float = 1.0
    pusher_cost: StateCostConfig = field(default_factory=_pusher_cost)
    block_cost: StateCostConfig = field(default_factory=_block_cost)
    joint_velocity_weight: float = 0.5
    test_conditions: tuple[PushCondition, ...] = field(default_factory=default_push_test_conditions)
    success_distance: float = 0.03

    def __post_init__(self) -> None:
        super().__post_init__()
        for name, slice_name, size in (("pusher_cost", "pusher_points", 3), ("block_cost", "block_points", 6)):
            cost = getattr(self, name)
            require(cost.slice_name == slice_name and len(cost.target) == size,
                    f"{name} must be a StateCostConfig on the {slice_name!r} slice with {size} targets, got {cost!r}")
