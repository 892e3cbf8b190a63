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
    nv = model.nv
    sizes = [sum(size for _, size in sensor.fields) for sensor in sensors]
    parts, rows, start, row = [], [], 0, 0
    for sensor, size in zip(sensors, sizes):
        parts.append(slice(start, start + size))
        rows.append(slice(row, row + sensor.jacobian_rows))
        start, row = start + size, row + sensor.jacobian_rows
    dX, n_rows = start, row
    X = np.empty((n, T, dX))
    U = np.empty((n, T, dU))
    jacobians = np.empty((n, T, n_rows, nv))

    batch = mujoco.batch.Batch(model, n, threads)
    for sensor in sensors:  # derived fields are copied out only once bound
        for name in sensor.batch_fields:
            batch.bind(name)
    qacc = batch.bind("qacc")
    qpos, qvel, ctrl = batch.bind("qpos"), batch.bind("qvel"), batch.bind("ctrl")
    # As MujocoAgent._reset: the model's defaults, the condition's joint angles and mocap bodies, mj_forward.
    batch.reset(stage=_NONE)
    qpos[:] = qpos0
    batch.bind("mocap_pos")[:] = mocap_pos
    batch.forward()

    low, high = -action_limits, action_limits
    failures: dict[int, str] = {}  # simulation -> the reference's message, at its first failure
    active = np.arange(n)
    for t in range(T):  # the control loop is inherently sequential in t
        everyone = active.size == n  # then slices, not gathers: the common case, and the cheap one
        ids = None if everyone else active.astype(np.int32)
        x = X[:, t] if everyone else np.empty((active.size, dX))
        jacobian = jacobians[:, t] if everyone else np.empty((active.size, n_rows, nv))
        for sensor, part, rows_of in zip(sensors, parts, rows):
            sensor.read_batch(batch, ids, x[:, part], jacobian[:, rows_of])
        if not everyone:
            X[active, t] = x
            jacobians[active, t] = jacobian
        u = controllers.act(t, which if everyone else which[active], x, noise[:, t] if everyone else noise[active, t])
        u_applied = np.clip(u, low, high)
        finite = np.isfinite(u_applied).all(axis=1)
        if everyone:
            U[:, t] = u_applied
        else:
            U[active, t] = u_applied
        if not finite.all():
            for i in np.flatnonzero(~finite):
                condition, sample = labels[active[i]]
                failures[int(active[i])] = (f"condition {condition}, sample {sample}, step {t}: the policy "
                                            f"returned a non-finite action {u[i]}")
            active, u_applied = active[finite], u_applied[finite]
            if active.size == 0:
                break
        ids = None if active.size == n else active.astype(np.int32)
        if ids is None:
            ctrl[:] = u_applied
        else:
            ctrl[ids] = u_applied
        errored = np.zeros(active.size, dtype=bool)
        try:
            # The position stage makes the sensors' poses current for the next step's reading.
            batch.step(ids, nstep=substeps, stage=_POSITION if t < T - 1 else _NONE)
        except mujoco.batch.SimulationError as error:  # the others ran to completion
            errored = np.isin(active, error.ids)
            for sim in error.ids:
                condition, sample = labels[sim]
                failures[int(sim)] = (f"condition {condition}, sample {sample}, step {t}: MuJoCo error: "
                                      f"{batch.error(int(sim))}")
        # The reference's checks: MuJoCo resets a simulation itself on NaN or huge values and only
        # counts a warning, so the counters are checked as well as the state; the negated
        # comparison also catches a NaN qacc.
        warning, accelerations = batch.warning, qacc
        positions, velocities = qpos, qvel
        if ids is not None:
            warning, accelerations, positions, velocities = warning[ids], qacc[ids], qpos[ids], qvel[ids]
        warned = (warning[:, _BLOWUP_WARNINGS, 1] > 0).any(axis=1)
        peak = np.abs(accelerations).max(axis=1)
        bad = (warned | ~np.isfinite(positions).all(axis=1) | ~np.isfinite(velocities).all(axis=1)
               | ~(peak <= max_qacc)) & ~errored
        for i in np.flatnonzero(bad):
            condition, sample = labels[active[i]]
            failures[int(active[i])] = (f"condition {condition}, sample {sample}, step {t}: simulation blew up "
                                        f"(max |qacc| = {peak[i]:.3g} rad/s² > {max_qacc:.3g}, or NaN / MuJoCo "
                                        "instability warning)")
        if (bad | errored).any():
            active = active[~(bad | errored)]
            if active.size == 0:
                break
    return X, U, jacobians, failures
