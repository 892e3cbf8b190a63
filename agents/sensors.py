"""Sensors of a MuJoCo rollout: each reads named slices of the state x from ``MjData``.

A sensor declares the slices it writes (``fields``: ordered ``(name, size)`` pairs, contiguous in
x) and how many rows of the point Jacobian it fills (``jacobian_rows``: the rows of
``SampleBatch.ee_jacobians``, d(points)/d(joint angles), that costs on points expand through).
The rollout loop refreshes the kinematics (``mj_kinematics``, ``mj_comPos``) before it calls
``read``, so sensors read current poses and may compute Jacobians.

``read_batch`` is the same reading for many simulations of a ``mujoco.batch.Batch`` at once, from
its live (nsim, ...) arrays: the batched rollout (``agents.batch_rollout``) binds the derived
fields a sensor names in ``batch_fields`` before the first call and computes the position stage
after every step, so they hold the current poses. Each sensor's batched reading is the same
arithmetic on the same values as its ``read``, so both give bit-identical states.
"""

from __future__ import annotations

from typing import Protocol, Sequence

import mujoco
import mujoco.batch
import numpy as np


def point_coordinates(index: int) -> slice:
    """The (x, y, z) of point ``index`` within a slice of P stacked points (3P,), as a slice of 3 entries."""
    return slice(3 * index, 3 * index + 3)


class Sensor(Protocol):
    """Writes its slices of x (and its rows of the point Jacobian) from the current ``MjData``."""

    fields: tuple[tuple[str, int], ...]
    jacobian_rows: int
    batch_fields: tuple[str, ...]

    def read(self, model: mujoco.MjModel, data: mujoco.MjData, out: np.ndarray, jacobian: np.ndarray) -> None:
        """Write this sensor's part of x into ``out`` (sum of its field sizes,) and its Jacobian rows
        into ``jacobian`` (jacobian_rows, nv); both are views into the rollout's buffers."""
        ...

    def read_batch(self, batch: mujoco.batch.Batch, ids: np.ndarray | None, out: np.ndarray,
                   jacobian: np.ndarray) -> None:
        """``read`` for the simulations ``ids`` of ``batch`` (sorted ints (n,), None: all n = nsim):
        write their parts of x into ``out`` (n, sum of field sizes) and their Jacobian rows into
        ``jacobian`` (n, jacobian_rows, nv), each row bit-identical to what ``read`` writes."""
        ...


class JointState:
    """Joint angles (rad) and velocities (rad/s) of a model whose coordinates are all joints.

    Args:
        model: the compiled model; nq must equal nv (hinge and slide joints only, task
            objects fixed or mocap), so that x holds qpos and qvel whole.
        position, velocity: the names of the two slices.
    """

    jacobian_rows = 0
    batch_fields = ()

    def __init__(self, model: mujoco.MjModel, position: str = "joint_pos", velocity: str = "joint_vel") -> None:
        if model.nq != model.nv:
            raise ValueError(f"JointState needs nq == nv (hinge and slide joints only), got nq={model.nq}, "
                             f"nv={model.nv}")
        self.fields = ((position, model.nq), (velocity, model.nv))
        self._nq = model.nq

    def read(self, model: mujoco.MjModel, data: mujoco.MjData, out: np.ndarray, jacobian: np.ndarray) -> None:
        out[:self._nq] = data.qpos
        out[self._nq:] = data.qvel

    def read_batch(self, batch: mujoco.batch.Batch, ids: np.ndarray | None, out: np.ndarray,
                   jacobian: np.ndarray) -> None:
        qpos, qvel = batch.bind("qpos"), batch.bind("qvel")
        out[:, :self._nq] = qpos if ids is None else qpos[ids]
        out[:, self._nq:] = qvel if ids is None else qvel[ids]


class SitePoints:
    """World positions of sites relative to a mocap body's origin (m), their velocities (m/s), and
    their Jacobians with respect to the joint angles (m/rad).

    Args:
        model: the compiled model.
        sites: names of P sites, consecutive in the model (one slice of ``site_xpos``).
        origin: a mocap body; the points are measured from its position (a target, a hole's bottom).
        points, velocities: the names of the two slices, 3P each (stacked xyz).
        offsets: where each point should be relative to the origin, (P, 3) metres, subtracted as
            well (a peg's points when fully inserted); None: the origin itself.
    """

    def __init__(self, model: mujoco.MjModel, sites: Sequence[str], origin: str, points: str,
                 velocities: str, offsets: np.ndarray | None = None) -> None:
        ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name) for name in sites]
        if min(ids) < 0:
            raise ValueError(f"SitePoints: site {sites[ids.index(min(ids))]!r} is not in the model")
        if ids != list(range(ids[0], ids[0] + len(ids))):
            raise ValueError(f"SitePoints: the sites {list(sites)} must be consecutive in the model, got ids {ids}")
        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, origin)
        if body < 0 or model.body_mocapid[body] < 0:
            raise ValueError(f"SitePoints: origin {origin!r} must be a mocap body of the model")
        self.fields = ((points, 3 * len(ids)), (velocities, 3 * len(ids)))
        self.jacobian_rows = 3 * len(ids)
        self.batch_fields = ("site_xpos",)
        self._site_ids = tuple(ids)
        self._site_bodies = tuple(int(model.site_bodyid[site]) for site in ids)
        self._rows = slice(ids[0], ids[0] + len(ids))
        self._mocap = int(model.body_mocapid[body])
        self._offsets = None if offsets is None else np.array(offsets, dtype=np.float64).reshape(len(ids), 3)

    def read(self, model: mujoco.MjModel, data: mujoco.MjData, out: np.ndarray, jacobian: np.ndarray) -> None:
        n = self.jacobian_rows
        relative = out[:n].reshape(-1, 3)
        np.subtract(data.site_xpos[self._rows], data.mocap_pos[self._mocap], out=relative)
        if self._offsets is not None:
            relative -= self._offsets
        for row, site in enumerate(self._site_ids):  # one MuJoCo call per site: it fills 3 rows
            mujoco.mj_jacSite(model, data, jacobian[3 * row:3 * row + 3], None, site)
        np.matmul(jacobian, data.qvel, out=out[n:])

    def read_batch(self, batch: mujoco.batch.Batch, ids: np.ndarray | None, out: np.ndarray,
                   jacobian: np.ndarray) -> None:
        n = self.jacobian_rows
        site_xpos, mocap_pos, qvel = batch.bind("site_xpos"), batch.bind("mocap_pos"), batch.bind("qvel")
        if ids is not None:
            site_xpos, mocap_pos, qvel = site_xpos[ids], mocap_pos[ids], qvel[ids]
        relative = site_xpos[:, self._rows] - mocap_pos[:, self._mocap, None]  # (n, P, 3)
        if self._offsets is not None:
            relative -= self._offsets
        out[:, :n] = relative.reshape(-1, n)
        for row, (site, body) in enumerate(zip(self._site_ids, self._site_bodies)):
            # mj_jacSite is mj_jac at the site's position on its body; Batch.jac runs the same
            # kinematics from each simulation's state. One call per site: it fills 3 rows of all.
            jacobian[:, 3 * row:3 * row + 3] = batch.jac(body, site_xpos[:, site], ids)[0]
        # A stack of (rows, nv) @ (nv, 1): per simulation the matrix-vector product of ``read``.
        out[:, n:] = np.matmul(jacobian, qvel[:, :, None])[:, :, 0]


class WorldSitePoints:
    """World positions of sites (m), stacked xyz: where the robot's own kinematics put them.

    A proprioceptive reading — a function of the joint angles alone, whatever the scene holds —
    for a policy that must relate its tool to something it only sees (e.g. a hole in a camera
    image); it fills no Jacobian rows (costs expand through :class:`SitePoints`).

    Args:
        model: the compiled model.
        sites: names of P sites, consecutive in the model (one slice of ``site_xpos``).
        points: the name of the slice, 3P.
    """

    jacobian_rows = 0
    batch_fields = ("site_xpos",)

    def __init__(self, model: mujoco.MjModel, sites: Sequence[str], points: str) -> None:
        ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name) for name in sites]
        if not ids or min(ids) < 0:
            raise ValueError(f"WorldSitePoints: sites {list(sites)} must be sites of the model")
        if ids != list(range(ids[0], ids[0] + len(ids))):
            raise ValueError(f"WorldSitePoints: the sites {list(sites)} must be consecutive in the model, got ids {ids}")
        self.fields = ((points, 3 * len(ids)),)
        self._rows = slice(ids[0], ids[0] + len(ids))

    def read(self, model: mujoco.MjModel, data: mujoco.MjData, out: np.ndarray, jacobian: np.ndarray) -> None:
        out[:] = data.site_xpos[self._rows].ravel()

    def read_batch(self, batch: mujoco.batch.Batch, ids: np.ndarray | None, out: np.ndarray,
                   jacobian: np.ndarray) -> None:
        site_xpos = batch.bind("site_xpos")
        out[:] = (site_xpos if ids is None else site_xpos[ids])[:, self._rows].reshape(len(out), -1)


class NamedJointState:
    """Angles (rad) and velocities (rad/s) of named hinge or slide joints, in a model that may also
    have other coordinates (a free-joint object's pose): x holds only these joints.

    Args:
        model: the compiled model.
        joints: names of hinge or slide joints, consecutive in ``qpos`` and in ``qvel``.
        position, velocity: the names of the two slices.
    """

    jacobian_rows = 0
    batch_fields = ()

    def __init__(self, model: mujoco.MjModel, joints: Sequence[str], position: str = "joint_pos",
                 velocity: str = "joint_vel") -> None:
        ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name) for name in joints]
        if not ids or min(ids) < 0:
            raise ValueError(f"NamedJointState: joints {list(joints)} must be joints of the model")
        hinge_or_slide = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
        if any(int(model.jnt_type[j]) not in hinge_or_slide for j in ids):
            raise ValueError(f"NamedJointState: joints {list(joints)} must all be hinge or slide joints")
        qpos, qvel = [int(model.jnt_qposadr[j]) for j in ids], [int(model.jnt_dofadr[j]) for j in ids]
        for name, addresses in (("qpos", qpos), ("qvel", qvel)):
            if addresses != list(range(addresses[0], addresses[0] + len(ids))):
                raise ValueError(f"NamedJointState: joints {list(joints)} must be consecutive in {name}, "
                                 f"got addresses {addresses}")
        self.fields = ((position, len(ids)), (velocity, len(ids)))
        self._n = len(ids)
        self._qpos = slice(qpos[0], qpos[0] + len(ids))
        self._qvel = slice(qvel[0], qvel[0] + len(ids))

    def read(self, model: mujoco.MjModel, data: mujoco.MjData, out: np.ndarray, jacobian: np.ndarray) -> None:
        out[:self._n] = data.qpos[self._qpos]
        out[self._n:] = data.qvel[self._qvel]

    def read_batch(self, batch: mujoco.batch.Batch, ids: np.ndarray | None, out: np.ndarray,
                   jacobian: np.ndarray) -> None:
        qpos, qvel = batch.bind("qpos")[:, self._qpos], batch.bind("qvel")[:, self._qvel]
        out[:, :self._n] = qpos if ids is None else qpos[ids]
        out[:, self._n:] = qvel if ids is None else qvel[ids]


class RelativeSitePoints:
    """World positions of sites relative to another site (m), on any bodies (an arm's tool, a free
    object, a mocap goal), and their relative velocities (m/s).

    No Jacobian rows: the points depend on the coordinates of both bodies, so a cost on them is a
    plain cost on their slice of x, not one expanded through the joint angles.

    Args:
        model: the compiled model.
        sites: names of P sites, consecutive in the model (one slice of ``site_xpos``).
        origin: the site the points are measured from.
        points, velocities: the names of the two slices, 3P each (stacked xyz).
    """

    jacobian_rows = 0
    batch_fields = ("site_xpos",)

    def __init__(self, model: mujoco.MjModel, sites: Sequence[str], origin: str, points: str,
                 velocities: str) -> None:
        ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name) for name in (*sites, origin)]
        if not sites or min(ids) < 0:
            raise ValueError(f"RelativeSitePoints: sites {list(sites)} and origin {origin!r} must be sites of the model")
        ids, origin_id = ids[:-1], ids[-1]
        if ids != list(range(ids[0], ids[0] + len(ids))):
            raise ValueError(f"RelativeSitePoints: the sites {list(sites)} must be consecutive in the model, got ids {ids}")
        self.fields = ((points, 3 * len(ids)), (velocities, 3 * len(ids)))
        self._n = 3 * len(ids)
        self._site_ids = tuple(ids) + (origin_id,)  # the origin's Jacobian comes last
        self._site_bodies = tuple(int(model.site_bodyid[site]) for site in self._site_ids)
        self._rows = slice(ids[0], ids[0] + len(ids))
        self._origin = origin_id
        self._jacobian = np.empty((self._n + 3, model.nv))  # the sites' then the origin's rows

    def read(self, model: mujoco.MjModel, data: mujoco.MjData, out: np.ndarray, jacobian: np.ndarray) -> None:
        n, J = self._n, self._jacobian
        np.subtract(data.site_xpos[self._rows], data.site_xpos[self._origin], out=out[:n].reshape(-1, 3))
        for row, site in enumerate(self._site_ids):
            mujoco.mj_jacSite(model, data, J[3 * row:3 * row + 3], None, site)
        relative = (J[:n].reshape(-1, 3, model.nv) - J[n:]).reshape(n, model.nv)
        np.matmul(relative, data.qvel, out=out[n:])

    def read_batch(self, batch: mujoco.batch.Batch, ids: np.ndarray | None, out: np.ndarray,
                   jacobian: np.ndarray) -> None:
        n = self._n
        site_xpos, qvel = batch.bind("site_xpos"), batch.bind("qvel")
        if ids is not None:
            site_xpos, qvel = site_xpos[ids], qvel[ids]
        out[:, :n] = (site_xpos[:, self._rows] - site_xpos[:, self._origin, None]).reshape(-1, n)
        # mj_jacSite is mj_jac at the site's position on its body, as in SitePoints.read_batch.
        J = np.stack([batch.jac(body, site_xpos[:, site], ids)[0]
                      for site, body in zip(self._site_ids, self._site_bodies)], axis=1)  # (m, P + 1, 3, nv)
        relative = (J[:, :-1] - J[:, -1:]).reshape(J.shape[0], n, -1)
        out[:, n:] = np.matmul(relative, qvel[:, :, None])[:, :, 0]
