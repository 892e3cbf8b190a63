"""The reach task's state x from what the robot measures: its joint angles and velocities.

On the robot nothing but the arm is measured, so x is rebuilt from (q, q̇) with the project's
pinocchio model of the Panda (:class:`agents.panda.kinematics.PandaKinematics`), laid out as the
simulated agent's sensors lay it out (:mod:`agents.panda.reach`): joint angles (7, rad), joint
velocities (7, rad/s), the three end-effector points minus the condition's target (9, m, world
frame), their velocities J(q) q̇ (9, m/s) and, where the task reads them, the same points in the
world frame (9, m).
"""

from __future__ import annotations

import numpy as np

from agents.panda.kinematics import PandaKinematics
from gps.errors import UserError
from gps.samples import StateLayout

#: The slices a reach state may hold, all of which follow from (q, q̇) and the target.
MEASURABLE_SLICES = ("joint_pos", "joint_vel", "ee_points", "ee_point_vel", "ee_world_points")


class ReachObservation:
    """x (dX,) of a reach task's ``layout`` at joint angles q and velocities q̇, for one target.

    Args:
        layout: the task's state layout; every slice must be one of ``MEASURABLE_SLICES``.
        target: the condition's target in the world, (3,), metres.
        kinematics: the pinocchio model (one per thread; built if None).

    Raises:
        UserError: the layout holds a slice the robot cannot measure (an object's pose, say).
    """

    def __init__(self, layout: StateLayout, target: np.ndarray, kinematics: PandaKinematics | None = None) -> None:
        unknown = [name for name in layout.names if name not in MEASURABLE_SLICES]
        if unknown:
            raise UserError(f"the task's state holds {unknown}, which the robot's joint sensors cannot measure; "
                            f"gps deploy rebuilds only {list(MEASURABLE_SLICES)}")
        self.layout = layout
        self.target = np.asarray(target, dtype=np.float64).reshape(3)
        self.kinematics = kinematics if kinematics is not None else PandaKinematics()

    def __call__(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """x (dX,) at q (7,, rad) and q̇ (7,, rad/s)."""
        q = np.asarray(q, dtype=np.float64)
        dq = np.asarray(dq, dtype=np.float64)
        points, jacobian = self.kinematics.points_and_jacobian(q)  # (P, 3) m, (3P, 7) m/rad
        values = {"joint_pos": q, "joint_vel": dq, "ee_points": (points - self.target).ravel(),
                  "ee_point_vel": jacobian @ dq, "ee_world_points": points.ravel()}
        x = np.empty(self.layout.dim)
        for name in self.layout.names:
            x[self.layout[name]] = values[name]
        return x

    def tcp_distance(self, q: np.ndarray) -> float:
        """Distance from the tool centre point (the first end-effector point) to the target, metres."""
        points = self.kinematics.ee_points(np.asarray(q, dtype=np.float64))
        return float(np.linalg.norm(points[0] - self.target))
