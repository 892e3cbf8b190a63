"""Reach conditions of the Panda task: initial arm configurations and reachable targets.

The generators below are deterministic in their arguments and return tuples of frozen conditions,
so each is memoised (``functools.cache``): the forward and inverse kinematics behind a set of
conditions run once per process, however often hyperparameter files, config defaults, ``gps
resume`` and ``gps eval`` ask for it.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
from gps.checks import require
from gps.config import Config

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


#: Joints of the arm: the length of every condition's ``initial_qpos``.
ARM_DOF = 7


def check_arm_pose(where: str, qpos: tuple[float, ...]) -> None:
    """``qpos`` has one angle per arm joint (rad)."""
    require(len(qpos) == ARM_DOF, f"{where} must be {ARM_DOF} joint angles (rad), got {qpos!r}")


@dataclass(frozen=True)
class ArmCondition(Config):
    """What every Panda task's condition starts with: the arm at rest; a task's condition adds its scene.

    Args:
        initial_qpos: the 7 arm joint angles at t = 0, rad (the arm starts at rest).
    """

    initial_qpos: tuple[float, ...]

    def __post_init__(self) -> None:
        super().__post_init__()
        check_arm_pose(f"{type(self).__name__}.initial_qpos", self.initial_qpos)


@dataclass(frozen=True)
class ReachCondition(ArmCondition):
    """One condition of the reach task.

    Args:
        initial_qpos: the 7 arm joint angles at t = 0, rad (the arm starts at rest).
        target: the target position in the world frame, metres.
    """

    target: tuple[float, float, float]


def cached_on_points(build: Callable[..., tuple]) -> Callable[..., tuple]:
    """``build(*point_sets)``, each argument a sequence of points (x, y[, z]), memoised (``functools.cache``)
    on its arguments made hashable: tuples of float tuples, which ``build`` receives. The same points give the
    same tuple of conditions, their inverse kinematics solved once per process."""
    cached = functools.cache(build)

    @functools.wraps(build)
    def call(*point_sets) -> tuple:
        return cached(*(tuple(tuple(float(v) for v in point) for point in points) for points in point_sets))

    return call


def _condition_from_configurations(kinematics, initial_qpos: np.ndarray, goal_qpos: np.ndarray) -> ReachCondition:
    target = kinematics.ee_points(goal_qpos)[0]
    return ReachCondition(tuple(initial_qpos.tolist()), tuple(target.tolist()))


def _draw_conditions(n: int, draw: Callable[[np.ndarray], ReachCondition | None], max_attempts: int,
                     failure: str) -> tuple[ReachCondition, ...]:
    """``n`` conditions from ``draw``, which is given the training initial configurations in turn (rad,
    (7,)) and returns a condition from it or None to be asked again.

    Raises:
        ValueError: ``failure``, after ``max_attempts`` draws that did not give ``n`` conditions.
    """
    ready = np.array(READY_QPOS)
    conditions: list[ReachCondition] = []
    attempts = 0
    while len(conditions) < n:
        attempts += 1
        if attempts > max_attempts:
            raise ValueError(failure)
        condition = draw(ready + np.array(_TRAINING_OFFSETS[len(conditions) % len(_TRAINING_OFFSETS)][0]))
        if condition is not None:
            conditions.append(condition)
    return tuple(conditions)


@functools.cache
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


def random_reach_conditions(n: int, seed: int, min_separation: float = 0.0,
                            exclude: tuple[ReachCondition, ...] = ()) -> tuple[ReachCondition, ...]:
    """``n`` conditions: the training initial configurations in turn, each with a random target.

    Targets are FK of random goal configurations, kept if 0.3–0.5 m from the
    start TCP, in front of the robot (x > 0.3 m), 0.12–0.5 m above the floor and
    |y| < 0.4 m; a target closer than ``min_separation`` (metres) to the target of one of
    ``exclude`` is redrawn (held-out targets kept away from the training ones). Deterministic
    given the arguments; without ``exclude`` the conditions do not depend on ``min_separation``.
    """
    return _random_reach_conditions(int(n), int(seed), float(min_separation), tuple(exclude))


@functools.cache
def _random_reach_conditions(n: int, seed: int, min_separation: float,
                             exclude: tuple[ReachCondition, ...]) -> tuple[ReachCondition, ...]:
    """:func:`random_reach_conditions`, memoised on its arguments made hashable."""
    from agents.panda.kinematics import PandaKinematics

    if n <= 0:
        raise ValueError(f"random_reach_conditions: n must be positive, got {n}")
    if not (math.isfinite(min_separation) and min_separation >= 0):
        raise ValueError(f"random_reach_conditions: min_separation must be a finite number >= 0, got {min_separation}")
    kinematics = PandaKinematics()
    rng = np.random.default_rng(seed)
    scale = np.array([0.8, 1.0, 0.3, 0.6, 0.3, 0.8, 0.0])
    excluded = np.array([c.target for c in exclude]).reshape(-1, 3)

    def draw(initial: np.ndarray) -> ReachCondition | None:
        goal = initial + rng.uniform(-1.0, 1.0, 7) * scale
        if np.any(goal < kinematics.lower_limits) or np.any(goal > kinematics.upper_limits):
            return None
        start, target = kinematics.ee_points(initial)[0], kinematics.ee_points(goal)[0]
        if not (0.3 < np.linalg.norm(target - start) < 0.5 and target[0] > 0.3 and 0.12 < target[2] < 0.5
                and abs(target[1]) < 0.4):
            return None
        if len(excluded) and np.min(np.linalg.norm(excluded - target, axis=1)) < min_separation:
            return None
        return _condition_from_configurations(kinematics, initial, goal)

    return _draw_conditions(n, draw, 10000 * n, f"random_reach_conditions: could not place {n} targets "
                                                f"(min_separation {min_separation} m too large?)")


def solve_tcp_ik(kinematics, initial_qpos: np.ndarray, target: np.ndarray, iterations: int = 200,
                 damping: float = 1e-2, tolerance: float = 1e-3) -> tuple[np.ndarray, float]:
    """Joint angles that put the tool centre point on ``target``: damped least squares on its position.

    Starts from ``initial_qpos`` and clips every iterate to the joint limits, so the answer is
    always within them.

    Args:
        kinematics: an ``agents.panda.kinematics.PandaKinematics``.
        initial_qpos: the starting joint angles, rad, (7,).
        target: the TCP position to reach, metres (world), (3,).
        iterations: at most this many Gauss-Newton steps.
        damping: λ of the step Δq = Jᵀ (J Jᵀ + λ² I)⁻¹ e.
        tolerance: stop once the residual is below this, metres.
    Returns:
        (q, residual): the joint angles (7,), rad, and |TCP(q) − target|, metres.
    """
    lower, upper = kinematics.lower_limits, kinematics.upper_limits
    target = np.asarray(target, dtype=np.float64)
    q = np.clip(np.asarray(initial_qpos, dtype=np.float64).copy(), lower, upper)
    residual = np.inf
    for _ in range(iterations):
        position, J = kinematics.tcp_position_and_jacobian(q)
        error = target - position
        residual = float(np.linalg.norm(error))
        if residual < tolerance:
            break
        step = J.T @ np.linalg.solve(J @ J.T + damping**2 * np.eye(3), error)
        q = np.clip(q + step, lower, upper)
    return q, residual


def vertical_tool_pose(kinematics, tip: np.ndarray, upper: float = 0.08) -> tuple[np.ndarray, float]:
    """Joint angles (7,) from the ready pose that put the tool vertical — its first tracked point at
    ``tip`` (3,), m, its second ``upper`` m straight above — and the residual, m (damped Gauss-Newton
    on ``kinematics.points_and_jacobian``)."""
    goal = np.stack([tip, tip + np.array([0.0, 0.0, upper])])
    q = np.array(READY_QPOS)
    error = np.full(6, np.inf)
    for _ in range(200):  # a few dozen steps converge
        positions, J = kinematics.points_and_jacobian(q)
        error = (goal - positions).ravel()
        if np.linalg.norm(error) < 1e-6:
            break
        q = np.clip(q + J.T @ np.linalg.solve(J @ J.T + 1e-4 * np.eye(6), error),
                    kinematics.lower_limits, kinematics.upper_limits)
    return q, float(np.linalg.norm(error))


def planar_reach_conditions(n: int, seed: int, height: float = 0.25, x_range: tuple[float, float] = (0.35, 0.65),
                            y_range: tuple[float, float] = (-0.3, 0.3), min_separation: float = 0.0,
                            exclude: tuple[ReachCondition, ...] = ()) -> tuple[ReachCondition, ...]:
    """``n`` conditions whose targets lie on the horizontal plane z = ``height`` (objects on a table).

    A fixed camera cannot tell where along its ray a point lies; with every target on one known
    plane, the target's image position determines it. Targets are uniform in
    ``x_range`` × ``y_range`` (metres, world); the training initial configurations are used in turn,
    and a target is kept only if damped-least-squares IK from that configuration reaches it within
    the joint limits with a residual below 1 mm (see :func:`solve_tcp_ik`). A target closer than
    ``min_separation`` (metres) to an earlier one or to one of ``exclude`` is redrawn.
    Deterministic given ``seed``.
    """
    return _planar_reach_conditions(int(n), int(seed), float(height), tuple(x_range), tuple(y_range),
                                    float(min_separation), tuple(exclude))


@functools.cache
def _planar_reach_conditions(n: int, seed: int, height: float, x_range: tuple[float, float],
                             y_range: tuple[float, float], min_separation: float,
                             exclude: tuple[ReachCondition, ...]) -> tuple[ReachCondition, ...]:
    """:func:`planar_reach_conditions`, memoised on its arguments made hashable."""
    from agents.panda.kinematics import PandaKinematics

    if n <= 0:
        raise ValueError(f"planar_reach_conditions: n must be positive, got {n}")
    if not (x_range[0] < x_range[1] and y_range[0] < y_range[1]):
        raise ValueError(f"planar_reach_conditions: empty ranges x {x_range}, y {y_range}")
    kinematics = PandaKinematics()
    rng = np.random.default_rng(seed)
    taken = [np.asarray(c.target) for c in exclude]

    def draw(initial: np.ndarray) -> ReachCondition | None:
        target = np.array([rng.uniform(*x_range), rng.uniform(*y_range), float(height)])
        if any(np.linalg.norm(target - other) < min_separation for other in taken):
            return None
        _, residual = solve_tcp_ik(kinematics, initial, target)
        if residual >= 1e-3:
            return None
        taken.append(target)
        return ReachCondition(tuple(initial.tolist()), tuple(target.tolist()))

    return _draw_conditions(n, draw, 1000 * n, f"planar_reach_conditions: could not place {n} reachable targets "
                                               f"(min_separation {min_separation} m too large?)")


@functools.cache
def spread_reach_conditions(n: int, seed: int, pool: int = 400) -> tuple[ReachCondition, ...]:
    """``n`` conditions whose targets cover the workspace of :func:`random_reach_conditions`.

    Draws ``pool`` random conditions and keeps ``n`` of them by farthest-point selection on the
    targets (each pick is the pool target farthest from those already kept, starting from the one
    nearest the pool's centroid), so that training targets reach into the corners of the workspace
    that held-out targets drawn from the same distribution may occupy. Deterministic given ``seed``.
    """
    if not 0 < n <= pool:
        raise ValueError(f"spread_reach_conditions: need 0 < n <= pool, got n={n}, pool={pool}")
    candidates = random_reach_conditions(pool, seed)
    targets = np.array([c.target for c in candidates])
    chosen = [int(np.argmin(np.linalg.norm(targets - targets.mean(axis=0), axis=1)))]
    nearest = np.linalg.norm(targets - targets[chosen[0]], axis=1)
    while len(chosen) < n:
        pick = int(np.argmax(nearest))
        chosen.append(pick)
        nearest = np.minimum(nearest, np.linalg.norm(targets - targets[pick], axis=1))
    return tuple(candidates[i] for i in chosen)


def scene_target_box(conditions: tuple[ReachCondition, ...], box) -> tuple[np.ndarray, np.ndarray]:
    """Where random scenes place the target: (low (3,), high (3,)), metres, of ``box`` ((x_min, y_min,
    z_min), (x_max, y_max, z_max)), or with ``box`` None the bounding box of ``conditions``' targets."""
    if box is None:
        targets = np.array([c.target for c in conditions])
        return targets.min(axis=0), targets.max(axis=0)
    low, high = np.asarray(box, dtype=float)
    return low, high


def scene_reach_conditions(conditions: tuple[ReachCondition, ...], n: int, seed: int, low: np.ndarray,
                           high: np.ndarray, aim_spread: float = 0.0) -> tuple[ReachCondition, ...]:
    """``n`` random scenes of a reach (``ReachTask.random_scenes``): the target uniform in the box
    ``low``–``high`` (3,), m, the arm from a random one of ``conditions``' initial configurations a
    fraction s of the way to an inverse-kinematics solution that puts the tool centre point on the
    aim point (s uniform in [0, 1] for three scenes in four, s = 1 for the fourth), its joints then
    perturbed by N(0, 0.03²) rad. The aim point is the target, or with ``aim_spread`` > 0 the target
    moved a distance uniform in [0, aim_spread] m in a uniform direction on its horizontal plane. A
    draw inverse kinematics cannot reach within the joint limits is drawn again."""
    from agents.panda.kinematics import PandaKinematics

    kinematics = PandaKinematics()
    rng = np.random.default_rng(seed)
    scenes: list[ReachCondition] = []
    attempts = 0
    while len(scenes) < n:
        attempts += 1
        if attempts > 100 * n:
            raise ValueError(f"random_scenes: inverse kinematics reaches too few targets in {low}–{high}")
        target = rng.uniform(low, high)
        start = np.asarray(conditions[rng.integers(len(conditions))].initial_qpos)
        aim = target
        if aim_spread > 0:
            distance, angle = aim_spread * rng.random(), rng.uniform(0.0, 2 * np.pi)
            aim = target + distance * np.array([np.cos(angle), np.sin(angle), 0.0])
        goal, residual = solve_tcp_ik(kinematics, start, aim)
        if residual >= 1e-3:
            continue
        fraction = 1.0 if rng.random() < 0.25 else rng.random()
        q = start + fraction * (goal - start) + rng.normal(0.0, 0.03, 7)
        q = np.clip(q, kinematics.lower_limits, kinematics.upper_limits)
        scenes.append(ReachCondition(tuple(q.tolist()), tuple(target.tolist())))
    return tuple(scenes)
