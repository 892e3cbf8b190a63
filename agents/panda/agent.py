"""What every Panda task's agent shares: its typed configuration, the model-based action gains and the
costs on the arm's own posture (joint limits, joint centring)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from agents.camera import CameraConfig
from agents.panda.model import PandaSceneConfig, urdf_joint_limits
from agents.rollout import RolloutConfig
from gps.checks import non_negative, not_empty, positive, require
from gps.config import Config
from gps.costs import StateBoundsCost, StateBoundsCostConfig, StateCost, StateCostConfig


@dataclass(frozen=True)
class PandaAgentConfig(Config):
    """The simulated torque-controlled Panda of a task (a task's config adds its ``conditions``).

    Args:
        T: control steps per rollout.
        control_period: seconds between actions; a whole multiple of ``physics_timestep``.
        physics_timestep: MuJoCo timestep, s.
        joint_damping: viscous damping per arm joint, N·m·s/rad.
        joint_armature: rotor inertia added per arm joint, kg·m².
        integrator: MuJoCo integrator ("implicitfast", "RK4", "Euler", "implicit").
        max_qacc: |joint acceleration| above which a rollout counts as blown up, rad/s².
        noise_smoothing: σ of the Gaussian time filter of the exploration noise, steps.
        camera: when set, ``sample`` renders one image per control step, stores
            them in ``SampleBatch.images`` and passes them to the policy as
            ``observation``; None: no images, the policy sees x only.
        camera_pos, camera_lookat, camera_fovy: where the scene's fixed ``workspace`` camera is
            (metres, world), the point it looks at (metres, world) and its vertical field of view
            (degrees); the defaults are :class:`agents.panda.model.PandaSceneConfig`'s.
        world_points: also read the tracked tool points in the world frame, after the rest of x
            (the task names the slice): where the arm's forward kinematics puts them, for a policy
            that sees the goal only in an image (the state's ``ee_points`` are relative to the goal).
    """

    T: int = 100
    control_period: float = 0.05
    physics_timestep: float = 0.005
    joint_damping: float = 0.5
    joint_armature: float = 0.1
    integrator: str = "implicitfast"
    max_qacc: float = 1.0e4
    noise_smoothing: float = 1.5
    camera: CameraConfig | None = None
    camera_pos: tuple[float, float, float] = PandaSceneConfig.camera_pos
    camera_lookat: tuple[float, float, float] = PandaSceneConfig.camera_lookat
    camera_fovy: float = PandaSceneConfig.camera_fovy
    world_points: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        name_of = type(self).__name__
        if hasattr(self, "conditions"):  # every task's config, which adds them
            not_empty(f"{name_of}.conditions", self.conditions)
        for name in ("T", "control_period", "physics_timestep", "max_qacc"):
            positive(f"{name_of}.{name}", getattr(self, name))
        for name in ("joint_damping", "joint_armature", "noise_smoothing"):
            non_negative(f"{name_of}.{name}", getattr(self, name))
        ratio = self.control_period / self.physics_timestep
        require(abs(ratio - round(ratio)) <= 1e-9 * ratio and round(ratio) >= 1,
                f"{name_of}.control_period ({self.control_period} s) must be a whole multiple of "
                f"physics_timestep ({self.physics_timestep} s)")
        self.scene()  # checks the integrator name and the camera

    @property
    def substeps(self) -> int:
        """Physics steps per control step."""
        return int(round(self.control_period / self.physics_timestep))

    def scene(self) -> PandaSceneConfig:
        """The scene's physical options."""
        return PandaSceneConfig(physics_timestep=self.physics_timestep, joint_damping=self.joint_damping,
                                joint_armature=self.joint_armature, integrator=self.integrator,
                                camera_pos=self.camera_pos, camera_lookat=self.camera_lookat,
                                camera_fovy=self.camera_fovy)

    def rollout(self) -> RolloutConfig:
        """The control loop's settings."""
        return RolloutConfig(T=self.T, control_period=self.control_period, substeps=self.substeps,
                             max_qacc=self.max_qacc, noise_smoothing=self.noise_smoothing, camera=self.camera)


class JointSpaceGains:
    """Joint acceleration per unit torque at a configuration, 1/diag(M(q) + armature), (7,), from
    pinocchio's mass matrix of the same URDF (the arm alone): the guessed double-integrator model of
    the initial LQR controller. Builds the pinocchio model on first use."""

    def __init__(self, armature: float) -> None:
        self.armature = armature
        self._kinematics = None

    def __call__(self, qpos: np.ndarray) -> np.ndarray:
        if self._kinematics is None:
            from agents.panda.kinematics import PandaKinematics

            self._kinematics = PandaKinematics()
        inertia = np.diag(self._kinematics.mass_matrix(np.asarray(qpos, dtype=np.float64))) + self.armature
        return 1.0 / inertia


def joint_limit_cost(weight: float, margin: float) -> StateBoundsCost:
    """0.5 · weight · (rad beyond ``margin`` inside the URDF's position limits)² per joint and step.

    Args:
        weight: w of the hinge, 1/rad².
        margin: the hinge starts this far inside each limit, rad.
    """
    lower, upper = urdf_joint_limits()
    return StateBoundsCost(StateBoundsCostConfig(slice_name="joint_pos", lower=tuple(lower.tolist()),
                                                 upper=tuple(upper.tolist()), margin=margin, weight=weight))


def joint_centring_cost(weight: float) -> StateCost:
    """0.5 · weight · Σ_i ((q_i − mid_i) / half-range_i)² per step, on the URDF's position limits.

    The classic joint-limit avoidance objective of redundancy resolution: a task that fixes fewer
    than 7 degrees of freedom of the hand (a point, or a peg's axis) leaves the arm a null space to
    drift in, and this term has a gradient everywhere in it, so the C-step sees it before a step
    carries a joint far from where the task's other samples and models have been.
    """
    lower, upper = urdf_joint_limits()
    return StateCost(StateCostConfig(slice_name="joint_pos", target=tuple(((lower + upper) / 2).tolist()),
                                     weights=tuple((4.0 / (upper - lower) ** 2).tolist()), l1=0.0, l2=weight))


def joint_velocity_cost(weight: float) -> StateCost:
    """0.5 · weight · Σ_i q̇_i² per step (rad/s): damps the arm's 7 joints toward rest."""
    return StateCost(StateCostConfig(slice_name="joint_vel", target=(0.0,) * 7, l1=0.0, l2=weight))


def choose_conditions(train: tuple, test: tuple, conditions: str, episodes: int, seed: int,
                      initial_joint_noise: float) -> tuple:
    """The conditions a task builds: ``train``, ``test`` or ``"all"`` of them, each repeated ``episodes`` times.

    Args:
        train, test: the task's training and held-out conditions (dataclasses with ``initial_qpos``, rad).
        conditions: which set (``gps.task.CONDITION_SETS``).
        episodes: repeat each condition this many times (condition index = base · episodes + e);
            repeat e > 0 starts at joint angles perturbed by N(0, initial_joint_noise²) rad.
        seed: seeds the perturbations.
        initial_joint_noise: std of the perturbation, rad.
    """
    chosen = {"train": train, "test": test, "all": train + test}.get(conditions)
    if chosen is None:
        raise ValueError(f"conditions must be 'train', 'test' or 'all', got {conditions!r}")
    if not chosen:
        raise ValueError("the task defines no test conditions")
    if episodes < 1:
        raise ValueError(f"episodes must be at least 1, got {episodes}")
    if not initial_joint_noise >= 0:
        raise ValueError(f"initial_joint_noise must be non-negative, got {initial_joint_noise}")
    if episodes == 1:
        return chosen
    rng = np.random.default_rng(seed)
    repeated = []
    for condition in chosen:
        repeated.append(condition)
        for _ in range(episodes - 1):  # draws in condition order: the same seed gives the same starts
            qpos = np.asarray(condition.initial_qpos) + initial_joint_noise * rng.standard_normal(7)
            repeated.append(dataclasses.replace(condition, initial_qpos=tuple(qpos.tolist())))
    return tuple(repeated)
