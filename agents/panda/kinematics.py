"""Pinocchio model of the Panda arm: end-effector points and gravity torques.

The same URDF as the MuJoCo scene, with the finger joints locked shut, so
q is the 7 arm joint angles (rad).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from agents.panda.assets import panda_urdf_path
from agents.panda.model import EE_SITES, FINGER_JOINTS, HAND_BODY


class PandaKinematics:
    """Forward kinematics of points in the hand (by default the three end-effector points) and the
    gravity vector.

    Args:
        points: ``(name, offset in the hand frame, metres)`` of the points ``ee_points`` returns;
            the first is the one ``tcp_position_and_jacobian`` follows.

    Holds its own ``pin.Model`` and ``pin.Data``; not thread-safe.
    """

    def __init__(self, points: tuple[tuple[str, tuple[float, float, float]], ...] = EE_SITES) -> None:
        full = pin.buildModelFromUrdf(str(panda_urdf_path()))
        lock = [full.getJointId(name) for name in FINGER_JOINTS]
        self.model: pin.Model = pin.buildReducedModel(full, lock, pin.neutral(full))
        hand = self.model.getFrameId(HAND_BODY)
        hand_frame = self.model.frames[hand]
        self._point_frames: list[int] = []
        for name, offset in points:
            placement = hand_frame.placement * pin.SE3(np.eye(3), np.asarray(offset, dtype=float))
            frame = pin.Frame(name, hand_frame.parentJoint, hand, placement, pin.FrameType.OP_FRAME)
            self._point_frames.append(self.model.addFrame(frame))
        self.data: pin.Data = self.model.createData()
        if self.model.nq != 7:
            raise RuntimeError(f"expected a 7-joint arm after locking the fingers, got nq={self.model.nq}")

    @property
    def lower_limits(self) -> np.ndarray:
        """Joint lower limits, rad, (7,)."""
        return np.array(self.model.lowerPositionLimit)

    @property
    def upper_limits(self) -> np.ndarray:
        """Joint upper limits, rad, (7,)."""
        return np.array(self.model.upperPositionLimit)

    def ee_points(self, q: np.ndarray) -> np.ndarray:
        """World positions of the points, metres, (P, 3) (point, xyz)."""
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        return np.stack([self.data.oMf[f].translation.copy() for f in self._point_frames])

    def gravity_torques(self, q: np.ndarray) -> np.ndarray:
        """Joint torques g(q) that hold the arm still against gravity, N·m, (7,)."""
        return np.array(pin.computeGeneralizedGravity(self.model, self.data, np.asarray(q, dtype=float)))

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Joint-space inertia matrix M(q) (composite rigid body algorithm), kg·m², (7, 7)."""
        M = pin.crba(self.model, self.data, np.asarray(q, dtype=float))
        return np.triu(M) + np.triu(M, 1).T  # crba fills the upper triangle

    def tcp_position_and_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World position of the tool centre point (the first end-effector point), metres, (3,),
        and its positional Jacobian with respect to the joint angles, m/rad, (3, 7)."""
        q = np.asarray(q, dtype=float)
        frame = self._point_frames[0]
        pin.framesForwardKinematics(self.model, self.data, q)
        position = self.data.oMf[frame].translation.copy()
        pin.computeJointJacobians(self.model, self.data, q)
        jacobian = pin.getFrameJacobian(self.model, self.data, frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3]
        return position, np.array(jacobian)

    def points_and_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World positions of the points, metres, (P, 3), and their positional Jacobians with respect
        to the joint angles, stacked xyz, m/rad, (3P, 7)."""
        q = np.asarray(q, dtype=float)
        pin.framesForwardKinematics(self.model, self.data, q)
        pin.computeJointJacobians(self.model, self.data, q)
        positions = np.stack([self.data.oMf[f].translation.copy() for f in self._point_frames])
        jacobian = np.concatenate([pin.getFrameJacobian(self.model, self.data, f,
                                                        pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3]
                                   for f in self._point_frames])
        return positions, jacobian
