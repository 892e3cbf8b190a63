"""Drawing-only additions to a video's frames: a grid on the floor, so that the arm's height and motion
read at a glance, and translucent spheres marking goals (a reach target's success radius). They are
geoms added to the render scene after ``mjv_updateScene`` — the model is untouched, so the physics
and every image a policy sees stay exactly as they are."""

from __future__ import annotations

from typing import Callable, Sequence

import mujoco
import numpy as np

#: Scene geoms a video renderer reserves for these decorations.
VIDEO_DECORATION_GEOMS = 128
GRID_RGBA = (0.85, 0.88, 0.92, 1.0)
GOAL_RGBA = (0.1, 0.8, 0.3, 0.25)


def _add_geom(scene: mujoco.MjvScene, kind: int, size, pos, rgba, mat=np.eye(3)) -> None:
    if scene.ngeom >= scene.maxgeom:
        return  # a full scene draws what it has
    mujoco.mjv_initGeom(scene.geoms[scene.ngeom], kind, np.asarray(size, dtype=np.float64),
                        np.asarray(pos, dtype=np.float64), np.asarray(mat, dtype=np.float64).ravel(),
                        np.asarray(rgba, dtype=np.float32))
    scene.ngeom += 1


def floor_grid(scene: mujoco.MjvScene, half_extent: float = 1.0, spacing: float = 0.1, height: float = 0.001) -> None:
    """Lines every ``spacing`` metres across the floor, ``half_extent`` around the robot's base."""
    ticks = np.arange(-half_extent, half_extent + 1e-9, spacing)
    for tick in ticks:
        _add_geom(scene, mujoco.mjtGeom.mjGEOM_BOX, (half_extent, 0.002, 0.0005), (0.0, tick, height), GRID_RGBA)
        _add_geom(scene, mujoco.mjtGeom.mjGEOM_BOX, (0.002, half_extent, 0.0005), (tick, 0.0, height), GRID_RGBA)


def decoration(goals: Sequence[tuple[Sequence[float], float]] = ()) -> Callable[[mujoco.MjvScene], None]:
    """The floor grid and a translucent sphere of each ``(position (3,), radius)`` in ``goals``, metres."""
    def decorate(scene: mujoco.MjvScene) -> None:
        floor_grid(scene)
        for position, radius in goals:
            _add_geom(scene, mujoco.mjtGeom.mjGEOM_SPHERE, (radius, radius, radius), position, GOAL_RGBA)
    return decorate
