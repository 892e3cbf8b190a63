"""Closed-loop rollouts of a torque-controlled MuJoCo model: the agent protocol of ``gps.task``.

One loop serves every task: reset to the condition's start (joint angles at rest, mocap bodies
placed), then per control step refresh the kinematics, let the sensors write x (and the point
Jacobians), render the camera image if there is one, ask the policy for u given x and its noise,
clip u to the actuator limits and advance ``substeps`` physics steps. Gravity compensation is the
model's (``body_gravcomp``, a passive force), so u acts on top of it. A rollout that blows up (NaN,
MuJoCo's instability warnings, or |qacc| above ``max_qacc``) raises ``SimulationError`` naming
where.

``MujocoAgent.sample_many`` rolls out several conditions' policies at once: linear-Gaussian
controllers on an agent without a camera step all their simulations together on MuJoCo's batch
stepping (``agents.batch_rollout``), bit-identical to this loop, which stays the reference.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from time import perf_counter
from typing import Sequence

import mujoco
import numpy as np

from agents.batch_rollout import batch_rollouts
from agents.camera import DEFAULT_CAMERA, CameraConfig, CameraRenderer, camera_id
from agents.video_scene import VIDEO_DECORATION_GEOMS
from agents.errors import SimulationError
from agents.rendering import select_gl_backend
from agents.sensors import Sensor
from gps.checks import batch_array, condition_index, non_negative, positive
from gps.config import Config
from gps.controllers import LinearGaussianController
from gps.controllers.stacked import StackedControllers
from gps.noise import make_noise
from gps.policy import Policy
from gps.samples import SampleBatch, StateLayout

_BLOWUP_WARNINGS = (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL)


@dataclass(frozen=True)
class RolloutConfig(Config):
    """The control loop.

    Args:
        T: control steps per rollout.
        control_period: seconds between actions.
        substeps: physics steps per control step.
        max_qacc: |joint acceleration| above which a rollout counts as blown up, rad/s².
        noise_smoothing: σ of the Gaussian time filter of the exploration noise, steps.
        camera: when set, every step is rendered (before the action is chosen), stored in
            ``SampleBatch.images`` and passed to the policy as ``observation``.
        camera_state: the contiguous state slices passed with the image as ``observation["state"]``.
        replayed: the state slice holding qpos, replayed by ``render_frames``.
    """

    T: int
    control_period: float
    substeps: int
    max_qacc: float
    noise_smoothing: float
    camera: CameraConfig | None = None
    camera_state: tuple[str, ...] = ("joint_pos", "joint_vel")
    replayed: str = "joint_pos"

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("T", "substeps", "control_period", "max_qacc"):
            positive(f"RolloutConfig.{name}", getattr(self, name))
        non_negative("RolloutConfig.noise_smoothing", self.noise_smoothing)


@dataclass(frozen=True)
class EpisodeStarts:
    """Where each condition's episodes start: at rest, at ``qpos``, with the mocap bodies at ``mocap_pos``.

    Args:
        qpos: (M, nq), rad.
        mocap_pos: (M, nmocap, 3), metres (world).
    """

    qpos: np.ndarray
    mocap_pos: np.ndarray

    def __post_init__(self) -> None:
        if self.qpos.ndim != 2 or self.mocap_pos.ndim != 3 or self.mocap_pos.shape[0] != self.qpos.shape[0] \
                or self.mocap_pos.shape[2] != 3:
            raise ValueError(f"EpisodeStarts: qpos must be (M, nq) and mocap_pos (M, nmocap, 3), got "
                             f"{self.qpos.shape} and {self.mocap_pos.shape}")

    @property
    def n_conditions(self) -> int:
        return self.qpos.shape[0]


def physics_from_spec(spec: mujoco.MjSpec):
    """The compiled spec as a ``dm_control.mujoco.Physics`` (named access, rendering). Compiled from
    the spec directly: MJCF text would round the URDF's inertias to 6 digits."""
    select_gl_backend()  # dm_control reads MUJOCO_GL once, when first imported
    from dm_control.mujoco import Physics, wrapper

    return Physics.from_model(wrapper.MjModel(spec.compile()))


class MujocoAgent:
    """Rolls out policies on one MuJoCo model, built once; one ``MjData``, so rollouts are sequential.

    Attributes:
        physics: the dm_control ``Physics`` (named access, rendering).
        layout: the sensors' slices of x, in order; ``dX = layout.dim``.
        dU, T: action dimension (the actuators), steps per rollout.
        dt: control period, s.
        n_conditions: number of conditions.
        action_limits: |u| is clipped to these, (dU,).
        camera_renderer: renders the per-step images when ``rollout.camera`` is set, else None.
        rendering_seconds: total time spent rendering rollout images (a counter, for timing).
    Raises:
        agents.rendering.RenderingUnavailableError: a camera is configured but no OpenGL backend works.
    """

    def __init__(self, physics, sensors: Sequence[Sensor], starts: EpisodeStarts, rollout: RolloutConfig,
                 action_limits: np.ndarray) -> None:
        model = physics.model.ptr
        self.physics = physics
        self.rollout = rollout
        self.starts = starts
        self.layout = StateLayout(tuple(field for sensor in sensors for field in sensor.fields))
        self.dX = self.layout.dim
        self.dU = model.nu
        self.T = rollout.T
        self.dt = rollout.control_period
        self.n_conditions = starts.n_conditions
        self.action_limits = np.asarray(action_limits, dtype=np.float64)
        if self.action_limits.shape != (self.dU,):
            raise ValueError(f"action_limits must be ({self.dU},), got {self.action_limits.shape}")
        self._action_low = -self.action_limits
        self._blowup_warnings = [physics.data.ptr.warning[w] for w in _BLOWUP_WARNINGS]
        if starts.qpos.shape[1] != model.nq or starts.mocap_pos.shape[1] != model.nmocap:
            raise ValueError(f"EpisodeStarts are for nq={starts.qpos.shape[1]}, nmocap={starts.mocap_pos.shape[1]}; "
                             f"the model has nq={model.nq}, nmocap={model.nmocap}")
        self._sensors = tuple(sensors)
        # Each sensor's contiguous part of x and of the Jacobian rows.
        self._readers, start, row = [], 0, 0
        for sensor in sensors:
            size = sum(size for _, size in sensor.fields)
            self._readers.append((sensor.read, slice(start, start + size), slice(row, row + sensor.jacobian_rows)))
            start, row = start + size, row + sensor.jacobian_rows
        self._jacobian_rows = row
        names = rollout.camera_state
        self._camera_state = slice(self.layout[names[0]].start, self.layout[names[-1]].stop)
        if self._camera_state.stop - self._camera_state.start != sum(self.layout[n].stop - self.layout[n].start
                                                                     for n in names):
            raise ValueError(f"camera_state {names} must be contiguous slices of the state, in order")
        self._replayed = self.layout[rollout.replayed]
        self.rendering_seconds = 0.0
        self.camera_renderer = CameraRenderer(model, rollout.camera) if rollout.camera is not None else None
        # Video frames: their own MjData (a replay never disturbs a rollout) and
        # one renderer per (height, width, camera), made on first use.
        self._frame_data = mujoco.MjData(model)
        self._frame_renderers: dict[tuple[int, int, str], CameraRenderer] = {}
        self._lineariser = None  # made on first use by linearise_dynamics

    def initial_state(self, condition: int) -> np.ndarray:
        """The state x_0 of a condition (at rest), (dX,)."""
        condition_index(condition, self.n_conditions)
        self._reset(condition)
        x = np.empty(self.dX)
        self._observe(x, np.empty((self._jacobian_rows, self.physics.model.ptr.nv)))
        return x

    def linearise_dynamics(self, X: np.ndarray, U: np.ndarray, condition: int) -> tuple[np.ndarray, np.ndarray]:
        """The control step linearised around each (X[t], U[t]) of ``condition`` by central differences
        (``agents.linearise``; the ``gps.task.LinearisesDynamics`` capability): F (T, dX, dX + dU),
        f (T, dX), entry T-1 zero.

        Raises:
            ValueError: the state holds no ``JointState`` slices, or the model has actuator activations.
        """
        condition_index(condition, self.n_conditions)
        if self._lineariser is None:
            from agents.linearise import ControlStepLineariser

            self._lineariser = ControlStepLineariser(self.physics.model.ptr, self._sensors, self.rollout.substeps,
                                                     self.action_limits)
        return self._lineariser.linearise(X, U, self.starts.mocap_pos[condition])

    def make_noise(self, rng: np.random.Generator, N: int) -> np.ndarray:
        """Exploration noise for N rollouts with this agent's T, dU and smoothing, (N, T, dU)."""
        return make_noise(rng, N, self.T, self.dU, self.rollout.noise_smoothing)

    def sample(self, policy: Policy, condition: int, noise: np.ndarray) -> SampleBatch:
        """Roll out N episodes of ``policy`` from ``condition``.

        Args:
            policy: anything with ``act(t, x, noise) -> u`` (u: (dU,)). With a camera it is called as
                ``act(t, x, noise, observation={"image": uint8 (3, H, W), "state": x[camera_state]})``,
                views into the returned batch (read-only by contract).
            condition: index of the condition.
            noise: standard-normal, time-smoothed noise, (N, T, dU).
        Returns:
            a SampleBatch with X (N, T, dX) (x_t is the state at which u_t is applied), U (N, T, dU)
            clipped actions, the noise, ``ee_jacobians`` (N, T, rows, nv) of the sensors' points
            (None if no sensor has any) and ``images`` uint8 (N, T, 3, H, W) (None without a camera).
        Raises:
            SimulationError: NaN or runaway accelerations, or a non-finite action.
        """
        condition_index(condition, self.n_conditions)
        noise = batch_array("noise", noise, (self.T, self.dU))
        N = noise.shape[0]
        X = np.empty((N, self.T, self.dX))
        U = np.empty((N, self.T, self.dU))
        jacobians = np.empty((N, self.T, self._jacobian_rows, self.physics.model.ptr.nv))
        camera = self.rollout.camera
        images = None if camera is None else np.empty((N, self.T, *camera.image_shape), dtype=np.uint8)
        for n in range(N):  # rollouts are sequential: one MjData, the simulator is stateful
            self._rollout(policy, condition, n, noise[n], X[n], U[n], jacobians[n], None if images is None else images[n])
        return SampleBatch(X=X, U=U, noise=noise, layout=self.layout,
                           ee_jacobians=jacobians if self._jacobian_rows else None, images=images)

    def sample_many(self, policies: Sequence[Policy], conditions: Sequence[int], noises: Sequence[np.ndarray],
                    threads: int = 1) -> list[SampleBatch]:
        """``[self.sample(p, c, e) for p, c, e in zip(policies, conditions, noises)]``, the same samples,
        with every rollout of every entry stepped together where it can.

        Linear-Gaussian controllers on an agent without a camera go through MuJoCo's batch stepping
        on ``threads`` threads (``agents.batch_rollout``): bit-identical states, actions and
        Jacobians, and the ``SimulationError`` that the loop would raise first. Other policies (a
        torch global policy, whose batched forward pass would not round as its one-row pass does)
        and camera agents roll out one after another through ``sample``.

        Args:
            policies: one per entry.
            conditions: the condition of each entry.
            noises: standard-normal, time-smoothed noise of each entry, (N_i, T, dU).
            threads: threads of the batch stepping, including the caller's (≥ 1).
        Returns:
            one SampleBatch per entry, as ``sample`` returns it.
        Raises:
            SimulationError: as the sequence of ``sample`` calls would raise first.
        """
        if len(policies) != len(conditions) or len(noises) != len(conditions):
            raise ValueError(f"sample_many needs one policy and one noise array per condition, got "
                             f"{len(policies)} policies, {len(conditions)} conditions and {len(noises)} noises")
        if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
            raise ValueError(f"threads must be a positive int, got {threads!r}")
        checked = []
        for condition, noise in zip(conditions, noises):
            condition_index(condition, self.n_conditions)
            checked.append(batch_array("noise", noise, (self.T, self.dU)))
        noises = checked
        counts = [noise.shape[0] for noise in noises]
        batched = (self.rollout.camera is None and sum(counts) > 0
                   and all(isinstance(p, LinearGaussianController) and p.K.shape == (self.T, self.dU, self.dX)
                           for p in policies))
        if not batched:
            return [self.sample(p, c, e) for p, c, e in zip(policies, conditions, noises)]
        which = np.repeat(np.arange(len(policies)), counts)
        condition_of = np.asarray(conditions, dtype=np.int64)[which]
        labels = [(int(c), n) for c, count in zip(conditions, counts) for n in range(count)]
        noise = np.concatenate(noises)
        X, U, jacobians, failures = batch_rollouts(
            self.physics.model.ptr, self._sensors, StackedControllers.from_controllers(policies), which,
            self.starts.qpos[condition_of], self.starts.mocap_pos[condition_of], noise,
            self.action_limits, self.rollout.substeps, self.rollout.max_qacc, threads, labels)
        if failures:
            # The reference fails on exactly the simulations the batch does, but the batch can see a
            # bad state one step sooner (see agents.batch_rollout): the first failing rollout is
            # replayed through the reference loop, which raises the loop's own error.
            first = min(failures)
            condition, n = labels[first]
            self._rollout(policies[which[first]], condition, n, noise[first], X[first], U[first], jacobians[first], None)
            raise SimulationError(failures[first])  # not reached unless the reference did not fail
        return self._entry_batches(noises, counts, X, U, jacobians)

    def _entry_batches(self, noises: Sequence[np.ndarray], counts: Sequence[int], X: np.ndarray, U: np.ndarray,
                       jacobians: np.ndarray) -> list[SampleBatch]:
        """The rollouts of all entries, stacked in entry order (X (n, T, dX), U (n, T, dU), jacobians
        (n, T, rows, nv)), cut into one SampleBatch per entry of ``counts[i]`` rollouts (copies)."""
        batches, start = [], 0
        for noise, count in zip(noises, counts):
            rows = slice(start, start + count)
            start += count
            batches.append(SampleBatch(X=X[rows].copy(), U=U[rows].copy(), noise=noise, layout=self.layout,
                                       ee_jacobians=jacobians[rows].copy() if self._jacobian_rows else None,
                                       images=None))
        return batches

    def _rollout(self, policy: Policy, condition: int, n: int, noise: np.ndarray,
                 X: np.ndarray, U: np.ndarray, jacobians: np.ndarray, images: np.ndarray | None) -> None:
        """One episode, writing into X (T, dX), U (T, dU), jacobians (T, rows, nv) and images (T, 3, H, W)."""
        data = self.physics.data.ptr
        self._reset(condition)
        observe, apply = self._observe, self.apply_action
        render = None if images is None else self.camera_renderer.render
        camera_state = self._camera_state
        for t in range(self.T):  # the control loop is inherently sequential in t
            x = X[t]
            observe(x, jacobians[t])
            if render is None:
                u = policy.act(t, x, noise[t])
            else:
                clock = perf_counter()
                image = render(data, out=images[t])  # the kinematics are current after observe
                self.rendering_seconds += perf_counter() - clock
                u = policy.act(t, x, noise[t], observation={"image": image, "state": x[camera_state]})
            apply(u, U[t], condition, n, t)

    def apply_action(self, u: np.ndarray, out: np.ndarray, condition: int, n: int, t: int) -> None:
        """One control step: clip u (dU,) to the actuator limits into ``out`` (dU,), apply it for
        ``substeps`` physics steps and check the result; ``condition``, ``n``, ``t`` name the step in errors.

        With ``start_episode`` and ``observe`` this is the control loop of ``sample``, one step at a
        time (``agents.gym_env`` drives the simulator through them).

        Raises:
            SimulationError: a non-finite action, NaN or runaway accelerations.
        """
        model, data = self.physics.model.ptr, self.physics.data.ptr
        np.clip(u, self._action_low, self.action_limits, out=out)
        if not np.isfinite(out).all():
            raise SimulationError(f"condition {condition}, sample {n}, step {t}: the policy returned a non-finite action {u}")
        data.ctrl[:] = out
        mujoco.mj_step(model, data, self.rollout.substeps)
        # MuJoCo resets the data itself on NaN/huge values and only counts a
        # warning, so the counters are checked as well as the state; the
        # negated comparison also catches a NaN qacc.
        qacc, max_qacc = data.qacc, self.rollout.max_qacc
        if (any(w.number for w in self._blowup_warnings) or not np.isfinite(data.qpos).all()
                or not np.isfinite(data.qvel).all() or not np.abs(qacc).max() <= max_qacc):
            raise SimulationError(
                f"condition {condition}, sample {n}, step {t}: simulation blew up "
                f"(max |qacc| = {np.abs(qacc).max():.3g} rad/s² > {max_qacc:.3g}, or NaN / MuJoCo instability warning)"
            )

    def start_episode(self, condition: int) -> None:
        """Put the simulator at rest at the condition's start (joint angles, mocap bodies)."""
        condition_index(condition, self.n_conditions)
        self._reset(condition)

    def observe(self, x: np.ndarray, jacobian: np.ndarray) -> None:
        """Write the current state into x (dX,) and the point Jacobians into jacobian (rows, nv)."""
        self._observe(x, jacobian)

    @property
    def jacobian_rows(self) -> int:
        """Rows of the sensors' point Jacobians (0 when no sensor has points)."""
        return self._jacobian_rows

    def _reset(self, condition: int) -> None:
        """At rest in the condition's joint angles, with its mocap bodies in place."""
        model, data = self.physics.model.ptr, self.physics.data.ptr
        mujoco.mj_resetData(model, data)
        data.qpos[:] = self.starts.qpos[condition]
        data.mocap_pos[:] = self.starts.mocap_pos[condition]
        mujoco.mj_forward(model, data)

    def _observe(self, x: np.ndarray, jacobian: np.ndarray) -> None:
        """Write the current state into x (dX,) and the point Jacobians into jacobian (rows, nv).

        Refreshes kinematics first: after ``mj_step`` the site poses still belong
        to the state before the last integration.
        """
        model, data = self.physics.model.ptr, self.physics.data.ptr
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        for read, part, rows in self._readers:
            read(model, data, x[part], jacobian[rows])

    # ----------------------------------------------------------------- benchmarks and images

    def raw_step_throughput(self, n_steps: int = 20000) -> float:
        """Physics steps per second of bare ``mujoco.mj_step`` on this model (zero action, condition 0)."""
        model = self.physics.model.ptr
        data = mujoco.MjData(model)
        data.qpos[:] = self.starts.qpos[0]
        data.mocap_pos[:] = self.starts.mocap_pos[0]
        mujoco.mj_forward(model, data)
        start = time.perf_counter()
        mujoco.mj_step(model, data, n_steps)
        return n_steps / (time.perf_counter() - start)

    def render(self, condition: int, qpos: np.ndarray, height: int = 64, width: int = 64,
               camera: str = DEFAULT_CAMERA) -> np.ndarray:
        """Camera image of the model at ``qpos`` (nq,) in the condition's scene, uint8 (H, W, 3).

        Raises:
            ValueError: unknown camera (the message lists the model's cameras).
            agents.rendering.RenderingUnavailableError: no OpenGL backend works; names the packages to install.
        """
        qpos = np.asarray(qpos, dtype=np.float64)
        nq = self._replayed.stop - self._replayed.start
        if qpos.shape != (nq,):
            raise ValueError(f"qpos must be ({nq},) joint angles, got {qpos.shape}")
        state = np.zeros(self.dX)
        state[self._replayed] = qpos
        return self.render_frames(state[None], condition, height=height, width=width, camera=camera)[0]

    def replay_qpos(self, X: np.ndarray, condition: int) -> np.ndarray:
        """The ``qpos`` that ``render_frames`` draws for states X (F, dX): (F, nq).

        The ``replayed`` slice gives the first coordinates; any others (an object's free joint) stay
        at the condition's start. A task whose state locates its objects overrides this.
        """
        angles = X[:, self._replayed]
        qpos = np.repeat(self.starts.qpos[condition][None], X.shape[0], axis=0)
        qpos[:, :angles.shape[1]] = angles
        return qpos

    def render_frames(self, X: np.ndarray, condition: int, height: int = 240, width: int = 320,
                      camera: str = DEFAULT_CAMERA, decorate=None) -> np.ndarray:
        """Images replaying the joint angles of states X in the condition's scene, for videos.

        Kinematics only (qpos set, ``mj_kinematics``): velocities and contacts do not matter to a
        picture. Uses its own MjData and one renderer per (height, width, camera), kept for later
        calls, so replays never disturb a rollout nor the per-step camera.

        Args:
            X: states, (T, dX) or (N, T, dX) (only the ``replayed`` slice is read, rad).
            condition: index of the condition (its objects are drawn where it puts them).
            height, width: image size, pixels (at most the model's offscreen buffer).
            camera: name of a camera of the model.
            decorate: drawing-only additions to each frame's scene
                (:meth:`agents.camera.CameraRenderer.render`), e.g. :func:`agents.video_scene.floor_grid`.
        Returns:
            uint8 (T, H, W, 3) or (N, T, H, W, 3).
        Raises:
            ValueError: bad shape or unknown camera (the message lists the model's cameras).
            agents.rendering.RenderingUnavailableError: no OpenGL backend works.
        """
        condition_index(condition, self.n_conditions)
        X = np.asarray(X, dtype=np.float64)
        if X.ndim not in (2, 3) or X.shape[-1] != self.dX:
            raise ValueError(f"X must be (T, {self.dX}) or (N, T, {self.dX}), got {X.shape}")
        model, data = self.physics.model.ptr, self._frame_data
        key = (int(height), int(width), str(camera))
        renderer = self._frame_renderers.get(key)
        if renderer is None:
            camera_id(model, camera)  # a clear ValueError before any GL work
            renderer = CameraRenderer(model, CameraConfig(height=key[0], width=key[1], camera=key[2]),
                                      extra_geoms=VIDEO_DECORATION_GEOMS)
            self._frame_renderers[key] = renderer
        joint_angles = self.replay_qpos(X.reshape(-1, self.dX), condition)
        frames = np.empty((joint_angles.shape[0], key[0], key[1], 3), dtype=np.uint8)
        mujoco.mj_resetData(model, data)
        data.mocap_pos[:] = self.starts.mocap_pos[condition]
        for frame, q in zip(frames, joint_angles):  # one draw call per frame: the GL context is sequential
            data.qpos[:] = q
            mujoco.mj_kinematics(model, data)
            renderer.render(data, out=frame, decorate=decorate)
        return frames.reshape(*X.shape[:-1], key[0], key[1], 3)
