"""Reach conditions of the Panda task: initial arm configurations and reachable targets."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Franka's "ready" pose, rad.
READY_QPOS: tuple[float, ...] = (0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4)

# (initial offset, goal offset) from READY_QPOS, rad. Targets are the FK of the
# goal configuration, so they are reachable by construction; each lies 0.38–0.43 m
# from the start TCP, in front of the robot (x > 0.35 m) and 0.17–0.34 m above the floor.
_TRAINING_OFFSETS: tuple[tuple[tuple[float, ...], tuple[float, ...]], ...] = (
    ((0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0), (0.5, 0.7, 0.1, 0.0, 0.1, 0.8, 0.0)),
    ((0.4, 0.1, 0.0, 0.2, 0.0, -0.1, 0.0), (-0.6, 0.5, -0.2, -0.1, -0.1, 0.6, 0.0)),
    ((-0.4, 0.1, 0.0, 0.2, 0.0, -0.1, 0.0), (0.4, 0.6, 0.1, -0.4, 0.0, 0.7, 0.0)),
    ((0.0, 0.3, 0.0, 0.3, 0.0, 0.0, 0.0), (-0.5, 0.7, 0.0, -0.1, 0.0, 0.7, 0.0)),
)


@dataclass(frozen=True)
class ReachCondition:
    """One condition of the reach task.

    Args:
        initial_qpos: the 7 arm joint angles at t = 0, rad (the arm starts at rest).
        target: the target position in the world frame, metres.
    """

    initial_qpos: tuple[float, ...]
    target: tuple[float, float, float]

    def __post_init__(self) -> None:
        for name, size in (("initial_qpos", 7), ("target", 3)):
            value = tuple(float(v) for v in getattr(self, name))
            if len(value) != size or not all(math.isfinite(v) for v in value):
                raise ValueError(f"ReachCondition.{name} must be {size} finite numbers, got {getattr(self, name)!r}")
            object.__setattr__(self, name, value)


def _condition_from_configurations(kinematics, initial_qpos: np.ndarray, goal_qpos: np.ndarray) -> ReachCondition:
    target = kinematics.ee_points(goal_qpos)[0]
    return ReachCondition(tuple(initial_qpos.tolist()), tuple(target.tolist()))


def default_reach_conditions() -> tuple[ReachCondition, ...]:
    """The 4 training conditions: distinct initial configurations, targets 0.38–0.43 m away."""
    from agents.panda.kinematics import PandaKinematics

    kinematics = PandaKinematics()
    ready = np.array(READY_QPOS)
    return tuple(
        _condition_from_configurations(kinematics, ready + initial, ready + initial + goal)
        for initial, goal in _TRAINING_OFFSETS
    )


def default_test_conditions(n: int = 8, seed: int = 1234) -> tuple[ReachCondition, ...]:
    """``n`` held-out conditions: training initial configurations with new random targets."""
    return random_reach_conditions(n, seed)


def random_reach_conditions(n: int, seed: int) -> tuple[ReachCondition, ...]:
    """``n`` conditions: the training initial configurations in turn, each with a random target.

    Targets are FK of random goal configurations, kept if 0.3–0.5 m from the
    start TCP, in front of the robot (x > 0.3 m), 0.12–0.5 m above the floor and
    |y| < 0.4 m. Deterministic given ``seed``.
    """
    from agents.panda.kinematics import PandaKinematics

    if n <= 0:
        raise ValueError(f"random_reach_conditions: n must be positive, got {n}")
    kinematics = PandaKinematics()
    rng = np.random.default_rng(seed)
    ready = np.array(READY_QPOS)
    scale = np.array([0.8, 1.0, 0.3, 0.6, 0.3, 0.8, 0.0])
    conditions: list[ReachCondition] = []
    while len(conditions) < n:
        initial = ready + np.array(_TRAINING_OFFSETS[len(conditions) % len(_TRAINING_OFFSETS)][0])
        goal = initial + rng.uniform(-1.0, 1.0, 7) * scale
        if np.any(goal < kinematics.lower_limits) or np.any(goal > kinematics.upper_limits):
            continue
        start, target = kinematics.ee_points(initial)[0], kinematics.ee_points(goal)[0]
        if 0.3 < np.linalg.norm(target - start) < 0.5 and target[0] > 0.3 and 0.12 < target[2] < 0.5 and abs(target[1]) < 0.4:
            conditions.append(_condition_from_configurations(kinematics, initial, goal))
    return tuple(conditions)
