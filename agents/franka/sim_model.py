"""The project's Panda as the robot model of franka-sim, the Franka protocol server used to test
deployment.

franka-sim simulates the arm in MuJoCo from an MJCF named by ``$FR3_MJCF``. It needs joints
``<p>joint1..7`` and a body ``<p>link7`` (``<p>`` is any prefix; ours is ``panda_``), takes the
geoms ``<p>linkN_collision`` for its self-collision monitor, switches the model's actuators off
(it applies the commanded torque itself) and compensates gravity on every body, as the real robot
does. It runs its own MuJoCo (older than the project's), so the file is written as plain MJCF
that both read: the attributes only the project's MuJoCo knows are left out.

The model is the one the policies were trained on (:func:`agents.panda.model.build_arm_spec`):
the same URDF, inertias, joint damping and armature, at franka-sim's 1 ms step.
"""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from agents.panda.model import ARM_JOINTS, PandaSceneConfig, build_arm_spec
from gps.io import atomic_write_bytes

#: franka-sim's physics step, s (one step per 1 kHz control cycle).
SIM_TIMESTEP = 0.001
#: Attributes the project's MuJoCo writes that franka-sim's MuJoCo (3.2) refuses.
_NEWER_ATTRIBUTES = ("colorspace", "content_type")
MJCF_NAME = "panda_franka_sim.xml"


@dataclass(frozen=True)
class SimRobotModel:
    """The files franka-sim is started with.

    Args:
        mjcf: the arm's MJCF (``$FR3_MJCF``).

    The server keeps handing libfranka its bundled FR3 URDF: libfranka's model needs the FR3's own
    URDF elements (``position_based_velocity_limits``), which the Panda's URDF lacks. Nothing here
    uses libfranka's model; the observation comes from the project's pinocchio model of the Panda.
    """

    mjcf: Path


def franka_sim_mjcf(scene: PandaSceneConfig = PandaSceneConfig()) -> str:
    """The MJCF text of the arm for franka-sim: the training scene's joint damping, armature and
    integrator at franka-sim's 1 ms step, collision geoms named ``panda_linkN_collision``, and no
    actuators, floor or camera."""
    scene = dataclasses.replace(scene, physics_timestep=SIM_TIMESTEP)
    spec = build_arm_spec(scene, gripper=True, name="panda_franka_sim")
    for index in range(8):
        body = spec.body(f"panda_link{index}")
        geoms = body.geoms
        if len(geoms) != 1:
            raise RuntimeError(f"panda_link{index} has {len(geoms)} collision geoms, expected 1")
        geoms[0].name = f"panda_link{index}_collision"
    root = ET.fromstring(spec.to_xml())
    for element in root.iter():
        for attribute in _NEWER_ATTRIBUTES:
            element.attrib.pop(attribute, None)
    names = {joint.get("name") for joint in root.iter("joint")}
    missing = [name for name in ARM_JOINTS if name not in names]
    if missing:
        raise RuntimeError(f"the arm's MJCF lacks the joints {missing}")
    return ET.tostring(root, encoding="unicode")


def write_sim_robot_model(folder: Path, scene: PandaSceneConfig = PandaSceneConfig()) -> SimRobotModel:
    """Write the arm's MJCF (:func:`franka_sim_mjcf`) into ``folder`` (created if missing)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    mjcf = folder / MJCF_NAME
    atomic_write_bytes(mjcf, franka_sim_mjcf(scene).encode())
    return SimRobotModel(mjcf=mjcf)
