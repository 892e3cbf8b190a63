"""The MuJoCo scene of a torque-controlled Franka Panda, built from example-robot-data's URDF.

The arm is gravity-compensated by MuJoCo (body ``gravcomp=1``, applied as a
passive force), so the actuator torques ``ctrl`` act *on top of* exact gravity
compensation, as on the real arm's torque interface. The fingers are welded
shut (their prismatic joints become fixed), so nq = nv = nu = 7.

The scene is the robot, a floor, a light and the fixed ``workspace`` camera. A task adds its
objects to the returned ``MjSpec`` before compiling it: a tool in the hand at the frame
``TOOL_FRAME`` (the hand's flange frame, z pointing out of the hand; build the scene with
``gripper=False`` to replace the fingers), and its objects as bodies of ``spec.worldbody``,
mocap bodies where a condition moves them.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

import mujoco
import numpy as np

from agents.panda.assets import panda_urdf_path, robots_dir
from gps.checks import non_negative, one_of, positive, require
from gps.config import Config

ARM_JOINTS: tuple[str, ...] = tuple(f"panda_joint{i}" for i in range(1, 8))
FINGER_JOINTS: tuple[str, ...] = ("panda_finger_joint1", "panda_finger_joint2")
FINGER_BODIES: tuple[str, ...] = ("panda_leftfinger", "panda_rightfinger")
HAND_BODY = "panda_hand"
#: Offset of the tool centre point (between the fingertips) in the hand frame, metres.
TCP_IN_HAND = (0.0, 0.0, 0.1034)
#: End-effector points in the hand frame, metres: the TCP and two points 5 cm
#: along the hand's x and y axes (distinct, non-collinear, so they fix orientation).
EE_SITES: tuple[tuple[str, tuple[float, float, float]], ...] = (
    ("ee_center", TCP_IN_HAND),
    ("ee_x", (0.05, 0.0, TCP_IN_HAND[2])),
    ("ee_y", (0.0, 0.05, TCP_IN_HAND[2])),
)
TOOL_FRAME = "tool_mount"
CAMERA = "workspace"
ARM_RGBA = (0.88, 0.88, 0.9, 1.0)
FLOOR_RGBA = (0.3, 0.36, 0.42, 1.0)
#: Site group hidden by MuJoCo's default visual options (groups 0–2 are shown):
#: the end-effector sites are bookkeeping, a real camera would not see them.
HIDDEN_SITE_GROUP = 4
_PACKAGE_PREFIX = "package://example-robot-data/robots/"


#: MuJoCo's integrators, by the names ``PandaSceneConfig.integrator`` takes.
INTEGRATORS = ("implicitfast", "RK4", "Euler", "implicit")


@dataclass(frozen=True)
class PandaSceneConfig(Config):
    """Physical options of the scene.

    Args:
        physics_timestep: MuJoCo timestep, s.
        joint_damping: viscous damping of each arm joint, N·m·s/rad.
        joint_armature: reflected rotor inertia added to each arm joint, kg·m².
        integrator: MuJoCo integrator name ("implicitfast", "RK4", "Euler", "implicit").
        camera_pos: position of the fixed ``workspace`` camera, metres (world).
            The default looks down 40° from the front right, 1.3 m from
            ``camera_lookat``: at 64×64 it frames the whole target region of
            the training and test conditions (x 0.3–0.7 m, |y| < 0.4 m, z
            0.12–0.5 m) and the arm in every condition's initial pose, and
            the floor fills the background (no horizon in view).
        camera_lookat: point the camera looks at, metres (world).
        camera_fovy: vertical field of view of the camera, degrees.
    """

    physics_timestep: float = 0.005
    joint_damping: float = 0.5
    joint_armature: float = 0.1
    integrator: str = "implicitfast"
    camera_pos: tuple[float, float, float] = (1.063, -0.54, 1.236)
    camera_lookat: tuple[float, float, float] = (0.3, 0.1, 0.4)
    camera_fovy: float = 45.0

    def __post_init__(self) -> None:
        super().__post_init__()
        positive("PandaSceneConfig.physics_timestep", self.physics_timestep)
        non_negative("PandaSceneConfig.joint_damping", self.joint_damping)
        non_negative("PandaSceneConfig.joint_armature", self.joint_armature)
        one_of("PandaSceneConfig.integrator", self.integrator, INTEGRATORS)
        require(0 < self.camera_fovy < 180, f"camera_fovy must be in (0, 180) degrees, got {self.camera_fovy}")
        require(not np.allclose(self.camera_pos, self.camera_lookat),
                f"camera_pos {self.camera_pos} must differ from camera_lookat {self.camera_lookat}")


def _urdf_arm_limits(attribute: str) -> np.ndarray:
    """One attribute of the URDF's ``<limit>`` of each of the 7 arm joints, (7,)."""
    root = ET.parse(panda_urdf_path()).getroot()
    limits = {j.get("name"): j.find("limit") for j in root.iter("joint") if j.find("limit") is not None}
    return np.array([float(limits[name].get(attribute)) for name in ARM_JOINTS])


def urdf_torque_limits() -> np.ndarray:
    """The URDF's effort limits of the 7 arm joints, N·m, (7,)."""
    return _urdf_arm_limits("effort")


def urdf_joint_limits() -> tuple[np.ndarray, np.ndarray]:
    """The URDF's position limits of the 7 arm joints, rad: (lower (7,), upper (7,))."""
    return _urdf_arm_limits("lower"), _urdf_arm_limits("upper")


def urdf_velocity_limits() -> np.ndarray:
    """The URDF's speed limits of the 7 arm joints, rad/s, (7,)."""
    return _urdf_arm_limits("velocity")


def _mujoco_ready_urdf() -> str:
    """The URDF with visuals removed, collision meshes made absolute and fingers fixed."""
    root = ET.parse(panda_urdf_path()).getroot()
    base = robots_dir()
    for link in root.iter("link"):
        for visual in link.findall("visual"):
            link.remove(visual)
    for mesh in root.iter("mesh"):
        filename = mesh.get("filename")
        if filename.startswith(_PACKAGE_PREFIX):
            filename = str(base / filename[len(_PACKAGE_PREFIX):])
        mesh.set("filename", filename.replace("/visual/", "/collision/").replace(".dae", ".stl"))
    for joint in root.iter("joint"):
        if joint.get("name") in FINGER_JOINTS:
            joint.set("type", "fixed")
            for child in list(joint):
                if child.tag not in ("parent", "child", "origin"):
                    joint.remove(child)
    mujoco_ext = ET.SubElement(root, "mujoco")
    ET.SubElement(mujoco_ext, "compiler", fusestatic="false", discardvisual="false", strippath="false")
    return ET.tostring(root, encoding="unicode")


def _camera_xyaxes(pos: np.ndarray, lookat: np.ndarray) -> np.ndarray:
    """MuJoCo ``xyaxes`` (6,) of a camera at ``pos`` looking at ``lookat`` with world z up."""
    forward = (lookat - pos) / np.linalg.norm(lookat - pos)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    return np.concatenate([right, up])


def build_panda_spec(config: PandaSceneConfig = PandaSceneConfig(), gripper: bool = True,
                     name: str = "panda_reach") -> mujoco.MjSpec:
    """The Panda scene as an ``MjSpec``: arm, motors, floor, camera, light, and the tool frame.

    Args:
        config: the physical options.
        gripper: keep the (welded) fingers and their end-effector sites ``EE_SITES``; False removes
            both, for a tool mounted at ``TOOL_FRAME`` instead.
        name: the model's name.
    """
    spec = build_arm_spec(config, gripper, name)
    _add_motors(spec)
    _add_surroundings(spec, config)
    return spec


def build_arm_spec(config: PandaSceneConfig = PandaSceneConfig(), gripper: bool = True,
                   name: str = "panda_arm") -> mujoco.MjSpec:
    """The arm alone as an ``MjSpec``: its bodies (gravity-compensated), joints (with ``config``'s
    damping and armature), the tool frame and, with ``gripper``, the end-effector sites; no motors,
    floor, light or camera. The scene of :func:`build_panda_spec` adds those."""
    spec = mujoco.MjSpec.from_string(_mujoco_ready_urdf())
    spec.modelname = name
    _set_options(spec, config)
    # Before anything else is added: these loops reach every body and geom of the robot, and only those.
    _set_robot_bodies(spec)
    set_joint_dynamics(spec, config)
    _add_hand_frames(spec, gripper)
    return spec


def _set_options(spec: mujoco.MjSpec, config: PandaSceneConfig) -> None:
    """The simulation's timestep and integrator, and the rendering's lighting and quality."""
    spec.option.timestep = config.physics_timestep
    spec.option.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{config.integrator.upper()}")
    spec.visual.headlight.ambient = [0.4, 0.4, 0.4]
    spec.visual.headlight.diffuse = [0.6, 0.6, 0.6]
    # Rendering cost: multisampling triples the time of a 64×64 frame under
    # software GL (llvmpipe) and a CNN does not need anti-aliasing; shadows
    # are off (the light casts none, no shadow map), the floor reflects nothing.
    spec.visual.quality.offsamples = 0
    spec.visual.quality.shadowsize = 0


def _set_robot_bodies(spec: mujoco.MjSpec) -> None:
    """Gravity compensation on every body, and every geom colliding with the floor only, in the arm's colour."""
    for body in spec.worldbody.find_all(mujoco.mjtObj.mjOBJ_BODY):
        body.gravcomp = 1.0  # cancels gravity exactly on every robot body (passive force)
    for geom in spec.worldbody.find_all(mujoco.mjtObj.mjOBJ_GEOM):
        # The arm collides with the floor only; self-collision of the convex
        # hulls is left out (non-adjacent links of the Panda rarely meet in reaching).
        geom.contype, geom.conaffinity = 1, 0
        geom.rgba = list(ARM_RGBA)


def set_joint_dynamics(spec: mujoco.MjSpec, config: PandaSceneConfig) -> None:
    """Each arm joint's viscous damping and armature from ``config``, no dry friction, and gravity
    compensation kept outside the actuators' force limits."""
    for name in ARM_JOINTS:
        joint = spec.joint(name)
        joint.damping = [config.joint_damping, 0.0, 0.0]  # MuJoCo 4: (linear, higher-order terms)
        joint.armature = config.joint_armature
        joint.frictionloss = 0.0
        joint.actgravcomp = False  # gravity compensation stays outside the torque limits


def _add_motors(spec: mujoco.MjSpec) -> None:
    """A torque motor on each arm joint, limited to the URDF's effort limit."""
    for name, limit in zip(ARM_JOINTS, urdf_torque_limits()):
        motor = spec.add_actuator(name=f"motor{name[-1]}", target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        motor.set_to_motor()
        motor.gear[0] = 1.0
        motor.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        motor.ctrlrange = [-limit, limit]
        motor.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        motor.forcerange = [-limit, limit]


def _add_hand_frames(spec: mujoco.MjSpec, gripper: bool) -> None:
    """The tool frame on the hand, and with ``gripper`` the end-effector sites; without it, no fingers."""
    hand = spec.body(HAND_BODY)
    hand.add_frame(name=TOOL_FRAME)  # the flange frame: a tool's geoms and sites are placed in it
    if gripper:
        for site_name, pos in EE_SITES:
            hand.add_site(name=site_name, pos=list(pos), size=[0.008, 0, 0], rgba=[0.1, 0.4, 0.9, 1.0],
                          group=HIDDEN_SITE_GROUP)
    else:
        for finger in FINGER_BODIES:
            spec.delete(spec.body(finger))


def _add_surroundings(spec: mujoco.MjSpec, config: PandaSceneConfig) -> None:
    """The sky, the floor, the light and the fixed ``workspace`` camera."""
    world = spec.worldbody
    # A plain gradient sky (seen only by cameras that look above the horizon);
    # a 32-pixel builtin texture costs nothing measurable per frame.
    spec.add_texture(name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX, builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
                     rgb1=[0.75, 0.82, 0.9], rgb2=[0.45, 0.55, 0.65], width=32, height=32)
    spec.add_material(name="floor", rgba=list(FLOOR_RGBA), reflectance=0.0, specular=0.0)
    world.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[6.0, 6.0, 0.05],
                   material="floor", contype=0, conaffinity=1)
    world.add_light(name="sun", pos=[0.5, 0.0, 3.0], dir=[0.0, 0.0, -1.0], castshadow=False,
                    diffuse=[0.6, 0.6, 0.6], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    pos = np.asarray(config.camera_pos, dtype=float)
    camera = world.add_camera(name=CAMERA, pos=pos.tolist(), fovy=float(config.camera_fovy))
    camera.alt.type = mujoco.mjtOrientation.mjORIENTATION_XYAXES
    camera.alt.xyaxes = _camera_xyaxes(pos, np.asarray(config.camera_lookat, dtype=float)).tolist()


def build_panda_model(config: PandaSceneConfig = PandaSceneConfig()) -> mujoco.MjModel:
    """The compiled scene with its gripper. Compiled from the spec directly: MJCF text would round
    the URDF's inertias to 6 digits."""
    return build_panda_spec(config).compile()
