"""Drawing-only additions to a video's frames: a grid on the floor, so that the arm's height and motion
read at a glance, legs and a shadow under a table top, so that a table stands on the floor instead of
floating above it, and translucent spheres marking goals (a reach target's success radius). They are
geoms added to the render scene after ``mjv_updateScene`` — the model is untouched, so the physics
and every image a policy sees stay exactly as they are."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import mujoco
import numpy as np

#: Scene geoms a video renderer reserves for these decorations.
VIDEO_DECORATION_GEOMS = 128
GRID_RGBA = (0.85, 0.88, 0.92, 1.0)
GOAL_RGBA = (0.1, 0.8, 0.3, 0.25)
SHADOW_RGBA = (0.05, 0.07, 0.1, 0.45)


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


@dataclass(frozen=True)
class Table:
    """A box standing on the floor (z = 0) on four legs: its top's centre and half-sizes, metres, and colour."""

    centre: tuple[float, float, float]
    half_size: tuple[float, float, float]
    rgba: tuple[float, float, float, float]

    @classmethod
    def from_geom(cls, model: mujoco.MjModel, name: str) -> "Table":
        """The table top of the model's box geom ``name``, a geom of the world body (so its position is
        its world position)."""
        geom = model.geom(name)
        if int(geom.bodyid[0]) != 0 or int(geom.type[0]) != mujoco.mjtGeom.mjGEOM_BOX:
            raise ValueError(f"a video's table is a box geom of the world body; {name!r} is not")
        return cls(tuple(float(v) for v in geom.pos), tuple(float(v) for v in geom.size),
                   tuple(float(v) for v in geom.rgba))


def table_legs(scene: mujoco.MjvScene, table: Table, thickness: float = 0.03) -> None:
    """Four square legs ``thickness`` metres across under the top's corners, from the floor to the
    top's underside, a shade darker than the top, and the top's shadow on the floor beneath it (the
    scene's light is overhead; its shadow maps are off for speed); none for a top on the floor."""
    (x, y, z), (hx, hy, hz) = table.centre, table.half_size
    bottom = z - hz
    if bottom <= 0.0:
        return
    _add_geom(scene, mujoco.mjtGeom.mjGEOM_BOX, (hx, hy, 0.0005), (x, y, 0.0015), SHADOW_RGBA)
    rgba = (*(0.7 * c for c in table.rgba[:3]), table.rgba[3])
    inset = thickness / 2
    for sx in (-1.0, 1.0):
        for sy in (-1.0, 1.0):
            _add_geom(scene, mujoco.mjtGeom.mjGEOM_BOX, (thickness / 2, thickness / 2, bottom / 2),
                      (x + sx * (hx - inset), y + sy * (hy - inset), bottom / 2), rgba)


def decoration(goals: Sequence[tuple[Sequence[float], float]] = (),
               tables: Sequence[Table] = ()) -> Callable[[mujoco.MjvScene], None]:
    """The floor grid, the legs of each of ``tables`` and a translucent sphere of each
    ``(position (3,), radius)`` in ``goals``, metres."""
    def decorate(scene: mujoco.MjvScene) -> None:
        floor_grid(scene)
        for table in tables:
            table_legs(scene, table)
        for position, radius in goals:
            _add_geom(scene, mujoco.mjtGeom.mjGEOM_SPHERE, (radius, radius, radius), position, GOAL_RGBA)
    return decorate
