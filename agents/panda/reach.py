"""Torque-controlled Panda reaching a target: the agent that rolls out policies in MuJoCo.

State x (dX = 32): joint angles (7, rad), joint velocities (7, rad/s), the three
end-effector points minus the target (9, metres, world frame) and their
velocities (9, m/s). Action u (dU = 7): joint torques (N·m) applied on top of
MuJoCo's exact gravity compensation, clipped to the URDF's effort limits.

With a camera configured, every control step is also rendered (before the
action is chosen) and a global policy receives the image and the joint state
instead of the privileged x: the target is only in the image.
"""

from __future__ import annotations

import math
import time
from time import perf_counter
from dataclasses import dataclass, field

import mujoco
import numpy as np

from agents.errors import SimulationError
from agents.panda.camera import CameraConfig, CameraRenderer, camera_id
from agents.panda.conditions import ReachCondition, default_reach_conditions
from agents.panda.model import CAMERA, EE_SITES, TARGET_BODY, PandaSceneConfig, build_panda_physics, urdf_torque_limits
from gps.noise import make_noise
from gps.policy import Policy
from gps.samples import SampleBatch, StateLayout

PANDA_REACH_LAYOUT = StateLayout((("joint_pos", 7), ("joint_vel", 7), ("ee_points", 9), ("ee_point_vel", 9)))
_BLOWUP_WARNINGS = (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL)


@dataclass(frozen=True)
class PandaReachConfig:
    """Configuration of the Panda reach agent.

    Args:
        conditions: the task's conditions (initial arm configuration and target).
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
    """

    conditions: tuple[ReachCondition, ...] = field(default_factory=default_reach_conditions)
    T: int = 100
    control_period: float = 0.05
    physics_timestep: float = 0.005
    joint_damping: float = 0.5
    joint_armature: float = 0.1
    integrator: str = "implicitfast"
    max_qacc: float = 1.0e4
    noise_smoothing: float = 1.5
    camera: CameraConfig | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.conditions, tuple) or not self.conditions:
            raise ValueError(f"PandaReachConfig.conditions must be a non-empty tuple, got {type(self.conditions).__name__}")
        for i, condition in enumerate(self.conditions):
            if not isinstance(condition, ReachCondition):
                raise ValueError(f"PandaReachConfig.conditions[{i}] must be a ReachCondition, got {type(condition).__name__}")
        if not isinstance(self.T, int) or isinstance(self.T, bool) or self.T <= 0:
            raise ValueError(f"PandaReachConfig.T must be a positive int, got {self.T!r}")
        for name in ("control_period", "physics_timestep", "max_qacc"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise ValueError(f"PandaReachConfig.{name} must be a positive number, got {value!r}")
        for name in ("joint_damping", "joint_armature", "noise_smoothing"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise ValueError(f"PandaReachConfig.{name} must be a non-negative number, got {value!r}")
        ratio = self.control_period / self.physics_timestep
        if abs(ratio - round(ratio)) > 1e-9 * ratio or round(ratio) < 1:
            raise ValueError(
                f"PandaReachConfig.control_period ({self.control_period} s) must be a whole multiple of "
                f"physics_timestep ({self.physics_timestep} s)"
            )
        PandaSceneConfig(integrator=self.integrator)  # validates the integrator name
        if self.camera is not None and not isinstance(self.camera, CameraConfig):
            raise ValueError(f"PandaReachConfig.camera must be a CameraConfig or None, got {type(self.camera).__name__}")

    @property
    def substeps(self) -> int:
        """Physics steps per control step."""
        return int(round(self.control_period / self.physics_timestep))


class PandaReachAgent:
    """Rolls out policies on the simulated Panda; one MuJoCo model, built once.

    Attributes:
        config: the agent's configuration.
        physics: the dm_control ``Physics`` (named access, rendering).
        layout: names the slices of x; ``layout.dim == dX == 32``.
        dX, dU, T: state and action dimensions, steps per rollout.
        dt: control period, s.
        n_conditions: number of conditions.
        torque_limits: URDF effort limits, N·m, (7,).
        camera_renderer: renders the per-step images when ``config.camera`` is set, else None.
    Raises:
        agents.rendering.RenderingUnavailableError: a camera is configured but
            no OpenGL backend works (names the system packages to install).
    """

    def __init__(self, config: PandaReachConfig | None = None) -> None:
        self.config = config if config is not None else PandaReachConfig()
        scene = PandaSceneConfig(
            physics_timestep=self.config.physics_timestep,
            joint_damping=self.config.joint_damping,
            joint_armature=self.config.joint_armature,
            integrator=self.config.integrator,
        )
        self.physics = build_panda_physics(scene)
        self.layout = PANDA_REACH_LAYOUT
        self.dX = self.layout.dim
        self.dU = 7
        self.T = self.config.T
        self.dt = self.config.control_period
        self.n_conditions = len(self.config.conditions)
        self.torque_limits = urdf_torque_limits()
        self._substeps = self.config.substeps

        model = self.physics.model.ptr
        if model.nq != 7 or model.nv != 7 or model.nu != 7:
            raise RuntimeError(f"Panda scene must have nq = nv = nu = 7, got {model.nq}, {model.nv}, {model.nu}")
        site_ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name) for name, _ in EE_SITES]
        if site_ids != list(range(site_ids[0], site_ids[0] + len(site_ids))):
            raise RuntimeError(f"end-effector sites must be consecutive in the model, got ids {site_ids}")
        self._site_ids = tuple(site_ids)
        self._site_rows = slice(site_ids[0], site_ids[0] + len(site_ids))
        self._target_mocap = int(model.body_mocapid[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, TARGET_BODY)])
        self._initial_qpos = np.array([c.initial_qpos for c in self.config.conditions])  # (M, 7), rad
        self._targets = np.array([c.target for c in self.config.conditions])  # (M, 3), metres
        self.rendering_seconds = 0.0  # total time spent rendering rollout images (a counter, for timing)
        self.camera_renderer = CameraRenderer(model, self.config.camera) if self.config.camera is not None else None
        # Video frames: their own MjData (a replay never disturbs a rollout) and
        # one renderer per (height, width, camera), made on first use.
        self._frame_data = mujoco.MjData(model)
        self._frame_renderers: dict[tuple[int, int, str], CameraRenderer] = {}

    # ----------------------------------------------------------------- conditions

    def condition_info(self, condition: int) -> dict:
        """JSON-ready description of a condition: ``initial_qpos`` (7, rad) and ``target`` (3, m)."""
        self._check_condition(condition)
        c = self.config.conditions[condition]
        return {"initial_qpos": list(c.initial_qpos), "target": list(c.target)}

    def initial_state(self, condition: int) -> np.ndarray:
        """The state x_0 of a condition (arm at rest), (dX,)."""
        self._check_condition(condition)
        self._reset(condition)
        x = np.empty(self.dX)
        self._observe_state(self.physics.model.ptr, self.physics.data.ptr, x, np.empty((9, 7)), self._targets[condition])
        return x

    def make_noise(self, rng: np.random.Generator, N: int) -> np.ndarray:
        """Exploration noise for N rollouts with this agent's T, dU and smoothing, (N, T, dU)."""
        return make_noise(rng, N, self.T, self.dU, self.config.noise_smoothing)

    def final_distance(self, samples: SampleBatch) -> np.ndarray:
        """Distance from the centre end-effector point to the target at the last step, metres, (N,)."""
        return np.linalg.norm(samples.state("ee_points")[:, -1, 0:3], axis=-1)

    # ----------------------------------------------------------------- rollouts

    def sample(self, policy: Policy, condition: int, noise: np.ndarray) -> SampleBatch:
        """Roll out N episodes of ``policy`` from ``condition``.

        Args:
            policy: anything with ``act(t, x, noise) -> u`` (u: (dU,), N·m). With
                a camera configured it is called as ``act(t, x, noise, observation=...)``
                with ``observation = {"image": uint8 (3, H, W), "state": float64 (14,)}``:
                the image of x_t and x_t's joint angles and velocities. Both are
                views into the returned batch (read-only by contract: do not modify).
            condition: index of the condition.
            noise: standard-normal, time-smoothed noise, (N, T, dU).
        Returns:
            a SampleBatch with X (N, T, dX) — x_t is the state at which u_t is
            applied — U (N, T, dU) clipped torques, the noise,
            ``ee_jacobians`` (N, T, 9, 7): d(ee points)/d(joint angles), metres/rad,
            and ``images`` uint8 (N, T, 3, H, W) (None without a camera).
        Raises:
            SimulationError: NaN or runaway accelerations, or a non-finite action.
        """
        self._check_condition(condition)
        noise = np.asarray(noise, dtype=np.float64)
        if noise.ndim != 3 or noise.shape[1:] != (self.T, self.dU):
            raise ValueError(f"noise must be (N, {self.T}, {self.dU}), got {noise.shape}")
        N = noise.shape[0]
        X = np.empty((N, self.T, self.dX))
        U = np.empty((N, self.T, self.dU))
        jacobians = np.empty((N, self.T, 9, 7))
        camera = self.config.camera
        images = None if camera is None else np.empty((N, self.T, *camera.image_shape), dtype=np.uint8)
        for n in range(N):  # rollouts are sequential: one MjData, the simulator is stateful
            self._rollout(policy, condition, n, noise[n], X[n], U[n], jacobians[n], None if images is None else images[n])
        return SampleBatch(X=X, U=U, noise=noise, layout=self.layout, ee_jacobians=jacobians, images=images)

    def _rollout(self, policy: Policy, condition: int, n: int, noise: np.ndarray,
                 X: np.ndarray, U: np.ndarray, jacobians: np.ndarray, images: np.ndarray | None) -> None:
        """One episode, writing into X (T, dX), U (T, dU), jacobians (T, 9, 7) and images (T, 3, H, W) in place."""
        model, data = self.physics.model.ptr, self.physics.data.ptr
        self._reset(condition)
        target = self._targets[condition]
        ctrl, qacc, qpos, qvel = data.ctrl, data.qacc, data.qpos, data.qvel
        warnings = [data.warning[w] for w in _BLOWUP_WARNINGS]
        low, high = -self.torque_limits, self.torque_limits
        max_qacc, substeps, step, observe = self.config.max_qacc, self._substeps, mujoco.mj_step, self._observe_state
        render = None if images is None else self.camera_renderer.render
        for t in range(self.T):  # the control loop is inherently sequential in t
            x = X[t]
            observe(model, data, x, jacobians[t], target)
            if render is None:
                u = policy.act(t, x, noise[t])
            else:
                clock = perf_counter()
                image = render(data, out=images[t])  # the kinematics are current after observe
                self.rendering_seconds += perf_counter() - clock
                # "state": joint angles and velocities, x[joint_pos] and x[joint_vel] (contiguous, 0:14)
                u = policy.act(t, x, noise[t], observation={"image": image, "state": x[0:14]})
            u_applied = U[t]
            np.clip(u, low, high, out=u_applied)
            if not np.isfinite(u_applied).all():
                raise SimulationError(f"condition {condition}, sample {n}, step {t}: the policy returned a non-finite action {u}")
            ctrl[:] = u_applied
            step(model, data, substeps)
            # MuJoCo resets the data itself on NaN/huge values and only counts a
            # warning, so the counters are checked as well as the state; the
            # negated comparison also catches a NaN qacc.
            if (any(w.number for w in warnings) or not np.isfinite(qpos).all() or not np.isfinite(qvel).all()
                    or not np.abs(qacc).max() <= max_qacc):
                raise SimulationError(
                    f"condition {condition}, sample {n}, step {t}: simulation blew up "
                    f"(max |qacc| = {np.abs(qacc).max():.3g} rad/s² > {max_qacc:.3g}, or NaN / MuJoCo instability warning)"
                )

    def _reset(self, condition: int) -> None:
        """Put the arm at rest in the condition's initial configuration and the target marker in place."""
        model, data = self.physics.model.ptr, self.physics.data.ptr
        mujoco.mj_resetData(model, data)
        data.qpos[:] = self._initial_qpos[condition]
        data.mocap_pos[self._target_mocap] = self._targets[condition]
        mujoco.mj_forward(model, data)

    def _observe_state(self, model: mujoco.MjModel, data: mujoco.MjData, x: np.ndarray, jacobian: np.ndarray,
                       target: np.ndarray) -> None:
        """Write the current state into x (dX,) and the point Jacobians into jacobian (9, 7).

        Refreshes kinematics first: after ``mj_step`` the site poses still belong
        to the state before the last integration.
        """
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        x[0:7] = data.qpos
        x[7:14] = data.qvel
        np.subtract(data.site_xpos[self._site_rows], target, out=x[14:23].reshape(3, 3))
        for row, site in enumerate(self._site_ids):
            mujoco.mj_jacSite(model, data, jacobian[3 * row:3 * row + 3], None, site)
        np.matmul(jacobian, data.qvel, out=x[23:32])

    def _check_condition(self, condition: int) -> None:
        if not 0 <= condition < self.n_conditions:
            raise IndexError(f"condition {condition} out of range; the agent has {self.n_conditions}")

    # ----------------------------------------------------------------- benchmarks and images

    def raw_step_throughput(self, n_steps: int = 20000) -> float:
        """Physics steps per second of bare ``mujoco.mj_step`` on this model (zero torque, condition 0)."""
        model = self.physics.model.ptr
        data = mujoco.MjData(model)
        data.qpos[:] = self._initial_qpos[0]
        mujoco.mj_forward(model, data)
        start = time.perf_counter()
        mujoco.mj_step(model, data, n_steps)
        return n_steps / (time.perf_counter() - start)

    def render(self, condition: int, qpos: np.ndarray, height: int = 64, width: int = 64,
               camera: str = CAMERA) -> np.ndarray:
        """Camera image of the arm at ``qpos`` (7, rad) with the condition's target, uint8 (H, W, 3).

        Raises:
            ValueError: unknown camera (the message lists the model's cameras).
            agents.rendering.RenderingUnavailableError: no OpenGL backend works; names the packages to install.
        """
        qpos = np.asarray(qpos, dtype=np.float64)
        if qpos.shape != (7,):
            raise ValueError(f"qpos must be (7,) joint angles, got {qpos.shape}")
        state = np.zeros(self.dX)
        state[self.layout["joint_pos"]] = qpos
        return self.render_frames(state[None], condition, height=height, width=width, camera=camera)[0]

    def render_frames(self, X: np.ndarray, condition: int, height: int = 240, width: int = 320,
                      camera: str = CAMERA) -> np.ndarray:
        """Images of the arm replaying the joint angles of states X with the condition's target, for videos.

        Kinematics only (qpos set, ``mj_kinematics``): velocities and contacts do
        not matter to a picture. Uses its own MjData and one renderer per
        (height, width, camera), kept for later calls, so replays never disturb
        a rollout nor the per-step camera.

        Args:
            X: states, (T, dX) or (N, T, dX) (only ``joint_pos`` is read, rad).
            condition: index of the condition (its target is drawn).
            height, width: image size, pixels (at most the model's 640×480 offscreen buffer).
            camera: name of a camera of the model.
        Returns:
            uint8 (T, H, W, 3) or (N, T, H, W, 3).
        Raises:
            ValueError: bad shape or unknown camera (the message lists the model's cameras).
            agents.rendering.RenderingUnavailableError: no OpenGL backend works.
        """
        self._check_condition(condition)
        X = np.asarray(X, dtype=np.float64)
        if X.ndim not in (2, 3) or X.shape[-1] != self.dX:
            raise ValueError(f"X must be (T, {self.dX}) or (N, T, {self.dX}), got {X.shape}")
        model, data = self.physics.model.ptr, self._frame_data
        key = (int(height), int(width), str(camera))
        renderer = self._frame_renderers.get(key)
        if renderer is None:
            camera_id(model, camera)  # a clear ValueError before any GL work
            renderer = CameraRenderer(model, CameraConfig(height=key[0], width=key[1], camera=key[2]))
            self._frame_renderers[key] = renderer
        joint_angles = X[..., self.layout["joint_pos"]].reshape(-1, 7)
        frames = np.empty((joint_angles.shape[0], key[0], key[1], 3), dtype=np.uint8)
        mujoco.mj_resetData(model, data)
        data.mocap_pos[self._target_mocap] = self._targets[condition]
        for frame, q in zip(frames, joint_angles):  # one draw call per frame: the GL context is sequential
            data.qpos[:] = q
            mujoco.mj_kinematics(model, data)
            renderer.render(data, out=frame)
        return frames.reshape(*X.shape[:-1], key[0], key[1], 3)
