"""Where a block-pushing episode starts: the pusher's tracked points, the block and the table, and the
conditions (an arm configuration at rest with the pusher vertical behind the block, the block's
start and the goal on the table)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agents.panda.conditions import ArmCondition, cached_on_points, vertical_tool_pose

PUSHER_RADIUS = 0.01  # metres
PUSHER_START = 0.06  # where the pusher leaves the hand, along the hand's z axis from the flange, metres
PUSHER_TIP = 0.17  # the centre of the pusher's spherical tip, along the hand's z axis, metres
#: The points the initial pose's inverse kinematics places: the tip, and a point 8 cm up the axis.
PUSHER_POINTS = (("pusher_tip", (0.0, 0.0, PUSHER_TIP)), ("pusher_upper", (0.0, 0.0, PUSHER_TIP - 0.08)))
BLOCK_HALF = 0.025  # half the block's edge, metres
TABLE_TOP = 0.2  # height of the table's surface, metres
BLOCK_Z = TABLE_TOP + BLOCK_HALF  # the block's centre at rest on the table, metres
#: The pusher tip's gap to the block's face at the start, metres.
STANDOFF = 0.03


@dataclass(frozen=True)
class PushCondition(ArmCondition):
    """One condition: the arm's joint angles at t = 0 (rad, at rest), the block's start (x, y) and the
    goal's (x, y) on the table (m); the block starts unrotated."""

    block: tuple[float, float]
    goal: tuple[float, float]

    @property
    def goal_position(self) -> np.ndarray:
        """Where the block's centre should end, world, (3,), metres."""
        return np.array([self.goal[0], self.goal[1], BLOCK_Z])

    @property
    def qpos(self) -> np.ndarray:
        """The whole model's qpos at t = 0: the arm's 7 angles, then the block's free joint (x, y, z, quaternion), (14,)."""
        return np.array([*self.initial_qpos, self.block[0], self.block[1], BLOCK_Z, 1.0, 0.0, 0.0, 0.0])


@cached_on_points
def push_conditions(blocks, goals) -> tuple[PushCondition, ...]:
    """Conditions whose arm starts at rest with the pusher vertical, its tip at the block centre's height,
    ``STANDOFF`` behind the block's face on the line from the goal through the block.

    Args:
        blocks, goals: (x, y) of each block start and its goal on the table, metres.
    The joint angles come from damped least squares on the pusher's two points from Franka's ready
    pose (pinocchio), solved once per process for each set of blocks and goals.
    """
    from agents.panda.kinematics import PandaKinematics

    if len(blocks) != len(goals):
        raise ValueError(f"push_conditions: {len(blocks)} blocks but {len(goals)} goals")
    kinematics = PandaKinematics(PUSHER_POINTS)
    conditions = []
    for block, goal in zip(blocks, goals):
        direction = np.subtract(goal, block)
        if np.linalg.norm(direction) < 1e-6:
            raise ValueError(f"push_conditions: the goal {goal} is where the block {block} starts")
        direction /= np.linalg.norm(direction)
        # The cube is unrotated: the distance from its centre to its face along ``direction``.
        reach = BLOCK_HALF / np.abs(direction).max()
        tip_xy = np.asarray(block) - direction * (reach + PUSHER_RADIUS + STANDOFF)
        tip = np.array([tip_xy[0], tip_xy[1], BLOCK_Z])
        q, residual = vertical_tool_pose(kinematics, tip)
        if residual > 1e-4:
            raise ValueError(f"push_conditions: no joint angles put the pusher behind block {block} (residual "
                             f"{residual:.3g} m)")
        conditions.append(PushCondition(tuple(q.tolist()), tuple(block), tuple(goal)))
    return tuple(conditions)


#: (block start, goal) on the table, metres: 11.7–12.1 cm pushes, away from the robot's base and sideways.
TRAINING_PUSHES = (((0.45, -0.10), (0.57, -0.10)), ((0.45, 0.10), (0.56, 0.15)),
                   ((0.55, -0.02), (0.61, -0.12)), ((0.52, 0.05), (0.60, 0.14)))
TEST_PUSHES = (((0.48, 0.0), (0.60, 0.0)), ((0.42, -0.02), (0.52, -0.09)), ((0.50, -0.14), (0.60, -0.20)),
               ((0.47, 0.16), (0.58, 0.20)), ((0.55, 0.08), (0.64, 0.02)), ((0.40, 0.05), (0.50, 0.11)))


def default_push_conditions() -> tuple[PushCondition, ...]:
    """The 4 training conditions (``TRAINING_PUSHES``)."""
    return push_conditions(*zip(*TRAINING_PUSHES))


def default_push_test_conditions() -> tuple[PushCondition, ...]:
    """6 held-out pushes (``TEST_PUSHES``)."""
    return push_conditions(*zip(*TEST_PUSHES))
