"""Where a peg-insertion episode starts: the peg's tracked points, the table, and the conditions (an
arm configuration at rest with the peg vertical above a hole, and the hole's place on the table)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agents.panda.conditions import ArmCondition, cached_on_points, vertical_tool_pose

PEG_RADIUS = 0.0075  # metres
PEG_LENGTH = 0.12
PEG_START = 0.06  # where the peg leaves the hand, along the hand's z axis from the flange, metres
#: The peg's tracked points in the hand frame: the tip, and a point 8 cm up the axis, metres.
PEG_POINTS = (("peg_tip", (0.0, 0.0, PEG_START + PEG_LENGTH)), ("peg_upper", (0.0, 0.0, PEG_START + PEG_LENGTH - 0.08)))
#: Where the points are, relative to the hole's bottom, when the peg is fully inserted, metres.
INSERTED = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.08]])
TABLE_TOP = 0.2  # height of the table's surface (the hole's bottom), metres


@dataclass(frozen=True)
class PegCondition(ArmCondition):
    """One condition: the arm's joint angles at t = 0 (rad, at rest) and the hole's (x, y) on the table (m)."""

    hole: tuple[float, float]

    @property
    def hole_bottom(self) -> np.ndarray:
        """The bottom of the bore, world, (3,), metres."""
        return np.array([self.hole[0], self.hole[1], TABLE_TOP])


@cached_on_points
def peg_conditions(holes, starts) -> tuple[PegCondition, ...]:
    """Conditions whose arm starts at rest with the peg vertical, its tip at hole + start (x, y, z), metres.

    Args:
        holes: (x, y) of each hole on the table, metres.
        starts: per hole, the tip's start relative to the hole's bottom, metres.
    The joint angles come from damped least squares on the peg's two points from Franka's ready
    pose (pinocchio), solved once per process for each set of holes and starts.
    """
    from agents.panda.kinematics import PandaKinematics

    kinematics = PandaKinematics(PEG_POINTS)
    conditions = []
    for hole, start in zip(holes, starts):
        q, residual = peg_pose(kinematics, hole, start)
        if residual > 1e-4:
            raise ValueError(f"peg_conditions: no joint angles put the peg above hole {hole} (residual "
                             f"{residual:.3g} m)")
        conditions.append(PegCondition(tuple(q.tolist()), tuple(hole)))
    return tuple(conditions)


def peg_pose(kinematics, hole, start) -> tuple[np.ndarray, float]:
    """Joint angles (7,) that put the peg vertical with its tip at hole + start (x, y, z), and the
    residual, m."""
    tip = np.array([hole[0], hole[1], TABLE_TOP]) + np.asarray(start, dtype=float)
    return vertical_tool_pose(kinematics, tip, upper=float(INSERTED[1, 2]))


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
