"""The push task's additions to the Panda scene: the pusher on the hand, the table, the block on a free
joint with its tracked sites, and the goal (a mocap body with a visual-only disc); see
:mod:`agents.panda.push` for the task."""

from __future__ import annotations

import mujoco

from agents.panda.model import TOOL_FRAME
from agents.panda.push_conditions import (BLOCK_HALF, BLOCK_Z, PUSHER_POINTS, PUSHER_RADIUS, PUSHER_START, PUSHER_TIP,
                                          TABLE_TOP)

BLOCK_MASS = 0.4  # kg
FRICTION = 0.4  # sliding friction of the pusher, the block and the table
GOAL_BODY = "goal"
BLOCK_BODY = "block"
#: The block's tracked sites in its own frame: its centre, and the centre of its +x face.
BLOCK_SITES = (("block_centre", (0.0, 0.0, 0.0)), ("block_face", (BLOCK_HALF, 0.0, 0.0)))


def add_pusher_block_and_goal(spec: mujoco.MjSpec, block_mass: float = BLOCK_MASS, friction: float = FRICTION) -> None:
    """The pusher on the tool frame with its tip site, the table, the block on a free joint with its
    sites, and the goal: a mocap body with a site at the block centre's height and a visual-only disc."""
    sliding = [friction, 0.005, 0.0001]
    tool = spec.frame(TOOL_FRAME)
    tool.add_geom(name="pusher", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                  size=[PUSHER_RADIUS, (PUSHER_TIP - PUSHER_START) / 2, 0],
                  pos=[0.0, 0.0, (PUSHER_START + PUSHER_TIP) / 2], mass=0.05, rgba=[0.2, 0.3, 0.8, 1.0],
                  contype=1, conaffinity=0, friction=sliding)
    tool.add_site(name=PUSHER_POINTS[0][0], pos=list(PUSHER_POINTS[0][1]), size=[0.005, 0, 0], group=4)
    world = spec.worldbody
    world.add_geom(name="table", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.35, 0.4, 0.02],
                   pos=[0.5, 0.0, TABLE_TOP - 0.02], rgba=[0.55, 0.45, 0.35, 1.0], contype=0, conaffinity=1,
                   friction=sliding)
    block = world.add_body(name=BLOCK_BODY, pos=[0.5, 0.0, BLOCK_Z])
    block.add_freejoint(name="block")
    block.add_geom(name="block", type=mujoco.mjtGeom.mjGEOM_BOX, size=[BLOCK_HALF] * 3, mass=block_mass,
                   rgba=[0.85, 0.55, 0.1, 1.0], contype=1, conaffinity=1, friction=sliding)
    for name, pos in BLOCK_SITES:
        block.add_site(name=name, pos=list(pos), size=[0.004, 0, 0], group=4)
    goal = world.add_body(name=GOAL_BODY, mocap=True, pos=[0.6, 0.0, BLOCK_Z])
    goal.add_site(name=GOAL_BODY, size=[0.004, 0, 0], group=4)
    goal.add_geom(name="goal", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.03, 0.0005, 0],
                  pos=[0.0, 0.0, -BLOCK_HALF + 0.0006], rgba=[0.1, 0.7, 0.2, 0.5], contype=0, conaffinity=0)


def free_joint_qpos(model: mujoco.MjModel, joint: str) -> tuple[slice, slice]:
    """Where a free joint is in qpos: its position (x, y, z, metres) and its orientation (quaternion w, x, y, z)."""
    address = int(model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, joint)])
    return slice(address, address + 3), slice(address + 3, address + 7)
