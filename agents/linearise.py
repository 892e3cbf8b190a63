"""The linearised control step of a MuJoCo agent, in the GPS state space, by central finite differences.

One control step maps (x_t, u_t) to x_{t+1}: set the simulator to the joint angles and velocities that
x_t holds (its ``JointState`` slices; every other slice of x — tracked points, their velocities — is a
function of them and of the condition's fixed mocap bodies), clip u_t to the actuator limits, take
``substeps`` physics steps (gravity compensation is the model's passive force), refresh the
kinematics and let the sensors write x_{t+1}. That is the rollout loop's step (``MujocoAgent``),
started from rest data (no solver warm start), so this linearisation is of the rollout's own map.

Its Jacobian is taken by central differences in the nq + nv joint coordinates and the dU actions:
2 (nq + nv + dU) control steps per time step, plus one at the expansion point. The columns of F for
the derived slices of x are zero: the map depends on x only through its joint slices. An action at
its limit is differenced across the clip, so its column is halved there.
"""

from __future__ import annotations

from typing import Sequence

import mujoco
import numpy as np

from agents.sensors import JointState, Sensor

#: Central-difference step in joint angles (rad), velocities (rad/s) and actions (the actuator's unit).
DEFAULT_EPS = 1e-6


class ControlStepLineariser:
    """Linearises one model's control step; its own ``MjData``, so it never disturbs a rollout.

    Args:
        model: the compiled model (nq == nv, no actuator activations).
        sensors: the agent's sensors, in the order they write x; one must be a ``JointState``.
        substeps: physics steps per control step.
        action_limits: |u| is clipped to these, (dU,).
        eps: central-difference step.
    Raises:
        ValueError: no ``JointState`` sensor, or a model whose state x does not determine (activations).
    """

    def __init__(self, model: mujoco.MjModel, sensors: Sequence[Sensor], substeps: int, action_limits: np.ndarray,
                 eps: float = DEFAULT_EPS) -> None:
        if model.na != 0:
            raise ValueError(f"the control step can be linearised only without actuator activations, the model has na={model.na}")
        if not eps > 0:
            raise ValueError(f"eps must be positive, got {eps!r}")
        self.model = model
        self.data = mujoco.MjData(model)
        self.substeps = int(substeps)
        self.action_limits = np.asarray(action_limits, dtype=np.float64)
        self.eps = float(eps)
        self._readers, start, rows = [], 0, 0
        self._joint_slice = None
        for sensor in sensors:
            size = sum(size for _, size in sensor.fields)
            if isinstance(sensor, JointState) and self._joint_slice is None:
                self._joint_slice = slice(start, start + size)
            self._readers.append((sensor.read, slice(start, start + size), slice(rows, rows + sensor.jacobian_rows)))
            start, rows = start + size, rows + sensor.jacobian_rows
        if self._joint_slice is None:
            raise ValueError("the control step can be linearised only when a JointState sensor puts qpos and qvel in x")
        self.dX = start
        self.dU = model.nu
        self._jacobian = np.empty((rows, model.nv))

    def _step(self, qpos_qvel: np.ndarray, u: np.ndarray, out: np.ndarray) -> None:
        """x_{t+1} into ``out`` (dX,) from [qpos; qvel] (nq + nv,) and the action u (dU,)."""
        model, data = self.model, self.data
        nq = model.nq
        data.qpos[:] = qpos_qvel[:nq]
        data.qvel[:] = qpos_qvel[nq:]
        data.qacc_warmstart[:] = 0.0
        data.time = 0.0
        np.clip(u, -self.action_limits, self.action_limits, out=data.ctrl)
        mujoco.mj_step(model, data, self.substeps)
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        for read, part, rows in self._readers:
            read(model, data, out[part], self._jacobian[rows])

    def linearise(self, X: np.ndarray, U: np.ndarray, mocap_pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """x_{t+1} ≈ F_t [x_t; u_t] + f_t around each (X[t], U[t]).

        Args:
            X: expansion states, (T, dX) (only the joint slices are read).
            U: expansion actions, (T, dU).
            mocap_pos: the condition's mocap body positions, (nmocap, 3), metres.

        Returns:
            F (T, dX, dX + dU) and f (T, dX); entry T-1 is zero (the last step has no successor).
        """
        X = np.asarray(X, dtype=np.float64)
        U = np.asarray(U, dtype=np.float64)
        T = X.shape[0]
        if X.shape != (T, self.dX) or U.shape != (T, self.dU):
            raise ValueError(f"X and U must be (T, {self.dX}) and (T, {self.dU}), got {X.shape} and {U.shape}")
        model, data = self.model, self.data
        mujoco.mj_resetData(model, data)
        data.mocap_pos[:] = mocap_pos
        joints = self._joint_slice
        n_joint = joints.stop - joints.start
        columns = np.r_[np.arange(joints.start, joints.stop), self.dX + np.arange(self.dU)]
        F = np.zeros((T, self.dX, self.dX + self.dU))
        f = np.zeros((T, self.dX))
        plus, minus, centre = np.empty(self.dX), np.empty(self.dX), np.empty(self.dX)
        eps = self.eps
        for t in range(T - 1):  # every step is its own expansion point
            z = np.concatenate([X[t, joints], U[t]])
            self._step(z[:n_joint], z[n_joint:], centre)
            for k, column in enumerate(columns):
                value = z[k]
                z[k] = value + eps
                self._step(z[:n_joint], z[n_joint:], plus)
                z[k] = value - eps
                self._step(z[:n_joint], z[n_joint:], minus)
                z[k] = value
                F[t, :, column] = (plus - minus) / (2 * eps)
            f[t] = centre - F[t] @ np.concatenate([X[t], U[t]])
        return F, f
