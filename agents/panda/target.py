"""The reach's target in the scene: a red sphere on a mocap body (each condition places it), that nothing
collides with."""

from __future__ import annotations

import mujoco

TARGET_BODY = "target"
#: Target sphere radius, metres: 4–7 pixels across at 64×64 from the default camera.
TARGET_RADIUS = 0.04
#: Pure red target (RGBA); nothing else in the scene is red, so a CNN (or a test) can find it.
TARGET_RGBA = (1.0, 0.0, 0.0, 1.0)


def add_target(spec: mujoco.MjSpec) -> None:
    """The target: an emissive, matte red sphere on a mocap body, that nothing collides with."""
    target = spec.worldbody.add_body(name=TARGET_BODY, mocap=True, pos=[0.5, 0.0, 0.4])
    # Emissive and matte, so the target stays saturated red under any lighting
    # (no white specular highlight); non-colliding, the arm reaches into it.
    spec.add_material(name="target", rgba=list(TARGET_RGBA), emission=0.6, specular=0.0, shininess=0.0,
                      reflectance=0.0)
    target.add_geom(name="target", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[TARGET_RADIUS, 0, 0],
                    material="target", contype=0, conaffinity=0)
