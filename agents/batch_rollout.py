"""Closed-loop rollouts of many simulations at once on MuJoCo's batch stepping (``mujoco.batch``).

The same control loop as ``MujocoAgent._rollout``, the reference, for every rollout of every
condition together: reset all simulations to their conditions' starts, then per control step read
the state of all of them (the sensors' ``read_batch``), let the stacked linear-Gaussian controllers
act on all of them in one vectorised product, clip, and advance every simulation ``substeps``
physics steps on ``threads`` threads (``Batch.step``, the GIL released). MuJoCo's batch runs each
simulation as a plain ``mj_step`` on its own integration state, whatever the thread count, and every
numpy operation here is the reference's operation row by row, so the samples are bit-identical to
the per-rollout loop's (``tests/test_batch_sampling.py``).

Blow-ups: a simulation whose action is non-finite, or which NaNs, warns of instability, exceeds
``max_qacc`` or raises a MuJoCo error, stops there, and is returned among the failures. A batch
checks the state (``mj_checkPos``, ``mj_checkVel``) also when it computes the position stage after
a step, so a state that the reference's next ``mj_step`` would find bad (and reset) is found one
step earlier here; the set of failing simulations is the same, but the step and message may differ.
The caller therefore replays the first failing simulation through the reference loop to raise
exactly its error (``MujocoAgent.sample_many``).
"""

from __future__ import annotations

from typing import Sequence

import mujoco
import mujoco.batch
import numpy as np

from agents.sensors import Sensor
from gps.controllers.stacked import StackedControllers

_BLOWUP_WARNINGS = [int(w) for w in (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQPOS,
                                     mujoco.mjtWarning.mjWARN_BADQVEL)]
_POSITION = mujoco.mjtStage.mjSTAGE_POS.value
_NONE = mujoco.mjtStage.mjSTAGE_NONE.value


def batch_rollouts(model: mujoco.MjModel, sensors: Sequence[Sensor], controllers: StackedControllers,
                   which: np.ndarray, qpos0: np.ndarray, mocap_pos: np.ndarray, noise: np.ndarray,
                   action_limits: np.ndarray, substeps: int, max_qacc: float, threads: int,
                   labels: Sequence[tuple[int, int]]) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[int, str]]:
    """Roll out n simulations of ``model`` together, each under its own controller.

    Args:
        model: the compiled model (the batch steps a copy).
        sensors: write x from the batch's arrays, in the state layout's order.
        controllers: the P controllers; simulation i follows ``which[i]`` (ints (n,)).
        qpos0: each simulation's initial joint angles, (n, nq), rad (at rest).
        mocap_pos: each simulation's mocap body positions, (n, nmocap, 3), metres.
        noise: standard-normal exploration noise, (n, T, dU).
        action_limits: |u| is clipped to these, (dU,).
        substeps: physics steps per control step.
        max_qacc: |joint acceleration| above which a simulation counts as blown up, rad/s².
        threads: the batch's threads, including the caller's.
        labels: (condition, sample) of each simulation, for the error messages.
    Returns:
        X (n, T, dX), U (n, T, dU) clipped actions, jacobians (n, T, rows, nv), and the failures:
        {simulation: what went wrong, where} (the arrays of a failed simulation are incomplete).
    """
    n, T, dU = noise.shape
    parts, rows, dX, n_rows = _sensor_slices(sensors)
    X = np.empty((n, T, dX))
    U = np.empty((n, T, dU))
    jacobians = np.empty((n, T, n_rows, model.nv))
    sims = _Simulations(model, sensors, n, threads, qpos0, mocap_pos, labels)
    low, high = -action_limits, action_limits
    for t in range(T):  # the control loop is inherently sequential in t
        active = sims.active
        everyone = active.size == n  # then slices, not gathers: the common case, and the cheap one
        x = sims.read(sensors, parts, rows, X[:, t], jacobians[:, t])
        u = controllers.act(t, which if everyone else which[active], x, noise[:, t] if everyone else noise[active, t])
        u_applied = np.clip(u, low, high)
        finite = np.isfinite(u_applied).all(axis=1)
        if everyone:
            U[:, t] = u_applied
        else:
            U[active, t] = u_applied
        if not finite.all():
            for i in np.flatnonzero(~finite):
                sims.fail(active[i], t, f"the policy returned a non-finite action {u[i]}")
            sims.active, u_applied = active[finite], u_applied[finite]
            if sims.active.size == 0:
                break
        ids = sims.ids()
        errored = sims.step(ids, u_applied, t, substeps, _POSITION if t < T - 1 else _NONE)
        bad = sims.blown_up(ids, errored, max_qacc, t)
        if (bad | errored).any():
            sims.active = sims.active[~(bad | errored)]
            if sims.active.size == 0:
                break
    return X, U, jacobians, sims.failures


def _sensor_slices(sensors: Sequence[Sensor]) -> tuple[list[slice], list[slice], int, int]:
    """Where each sensor writes: its part of x and its rows of the point Jacobian, then dX and the rows in all."""
    sizes = [sum(size for _, size in sensor.fields) for sensor in sensors]
    parts, rows, start, row = [], [], 0, 0
    for sensor, size in zip(sensors, sizes):
        parts.append(slice(start, start + size))
        rows.append(slice(row, row + sensor.jacobian_rows))
        start, row = start + size, row + sensor.jacobian_rows
    return parts, rows, start, row


class _Simulations:
    """The n simulations of one :func:`batch_rollouts` call: the batch and its bound arrays, those still
    running (``active``, sorted ints) and what stopped the others (``failures``: simulation -> the
    reference's message, at its first failure)."""

    def __init__(self, model: mujoco.MjModel, sensors: Sequence[Sensor], n: int, threads: int, qpos0: np.ndarray,
                 mocap_pos: np.ndarray, labels: Sequence[tuple[int, int]]) -> None:
        batch = self.batch = mujoco.batch.Batch(model, n, threads)
        for sensor in sensors:  # derived fields are copied out only once bound
            for name in sensor.batch_fields:
                batch.bind(name)
        self.qacc = batch.bind("qacc")
        self.qpos, self.qvel, self.ctrl = batch.bind("qpos"), batch.bind("qvel"), batch.bind("ctrl")
        # As MujocoAgent._reset: the model's defaults, the condition's joint angles and mocap bodies, mj_forward.
        batch.reset(stage=_NONE)
        self.qpos[:] = qpos0
        batch.bind("mocap_pos")[:] = mocap_pos
        batch.forward()
        self.n, self.labels = n, labels
        self.active = np.arange(n)
        self.failures: dict[int, str] = {}

    def ids(self) -> np.ndarray | None:
        """The running simulations as the batch takes them: None for all n, else their ids, int32."""
        return None if self.active.size == self.n else self.active.astype(np.int32)

    def fail(self, sim: int, t: int, what: str) -> None:
        """Record that simulation ``sim`` failed at step ``t``, in the reference loop's words."""
        condition, sample = self.labels[sim]
        self.failures[int(sim)] = f"condition {condition}, sample {sample}, step {t}: {what}"

    def read(self, sensors: Sequence[Sensor], parts: Sequence[slice], rows: Sequence[slice], x_t: np.ndarray,
             jacobian_t: np.ndarray) -> np.ndarray:
        """The running simulations' states (active, dX), also written into their rows of ``x_t`` (n, dX)
        and of ``jacobian_t`` (n, rows, nv), the step's arrays."""
        everyone = self.active.size == self.n
        ids = self.ids()
        x = x_t if everyone else np.empty((self.active.size, x_t.shape[1]))
        jacobian = jacobian_t if everyone else np.empty((self.active.size,) + jacobian_t.shape[1:])
        for sensor, part, rows_of in zip(sensors, parts, rows):
            sensor.read_batch(self.batch, ids, x[:, part], jacobian[:, rows_of])
        if not everyone:
            x_t[self.active] = x
            jacobian_t[self.active] = jacobian
        return x

    def step(self, ids: np.ndarray | None, u_applied: np.ndarray, t: int, substeps: int, stage: int) -> np.ndarray:
        """Apply the running simulations' actions and advance them ``substeps`` physics steps to
        ``stage``; which of them raised a MuJoCo error, bool (active,)."""
        if ids is None:
            self.ctrl[:] = u_applied
        else:
            self.ctrl[ids] = u_applied
        errored = np.zeros(self.active.size, dtype=bool)
        try:
            # The position stage makes the sensors' poses current for the next step's reading.
            self.batch.step(ids, nstep=substeps, stage=stage)
        except mujoco.batch.SimulationError as error:  # the others ran to completion
            errored = np.isin(self.active, error.ids)
            for sim in error.ids:
                self.fail(sim, t, f"MuJoCo error: {self.batch.error(int(sim))}")
        return errored

    def blown_up(self, ids: np.ndarray | None, errored: np.ndarray, max_qacc: float, t: int) -> np.ndarray:
        """Which running simulations that raised no error blew up in the step, bool (active,), recorded."""
        # The reference's checks: MuJoCo resets a simulation itself on NaN or huge values and only
        # counts a warning, so the counters are checked as well as the state; the negated
        # comparison also catches a NaN qacc.
        warning, accelerations = self.batch.warning, self.qacc
        positions, velocities = self.qpos, self.qvel
        if ids is not None:
            warning, accelerations, positions, velocities = warning[ids], self.qacc[ids], self.qpos[ids], self.qvel[ids]
        warned = (warning[:, _BLOWUP_WARNINGS, 1] > 0).any(axis=1)
        peak = np.abs(accelerations).max(axis=1)
        bad = (warned | ~np.isfinite(positions).all(axis=1) | ~np.isfinite(velocities).all(axis=1)
               | ~(peak <= max_qacc)) & ~errored
        for i in np.flatnonzero(bad):
            self.fail(self.active[i], t, f"simulation blew up (max |qacc| = {peak[i]:.3g} rad/s² > {max_qacc:.3g}, "
                      "or NaN / MuJoCo instability warning)")
        return bad
