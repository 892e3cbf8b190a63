"""A penalty on the end-effector points' distance from their targets, through the arm's Jacobians."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gps.checks import non_negative, require
from gps.config import Config
from gps.costs import common
from gps.costs.base import CostExpansion
from gps.costs.penalty import penalty_expansion, penalty_value
from gps.costs.ramps import ramp_weights
from gps.samples import SampleBatch

POINTS_SLICE = "ee_points"  # 3P values: the points minus their targets, metres
JOINTS_SLICE = "joint_pos"  # the joint angles the Jacobians differentiate by
VELOCITY_SLICE = "ee_point_vel"  # 3P values: the points' velocities, m/s


@dataclass(frozen=True)
class EndEffectorCostConfig(Config):
    """Configuration of ``EndEffectorCost``.

    Args:
        point_weights: per-coordinate weights >= 0, length 3P (stacked xyz); None means ones.
        penalty: ``"l2_l1"`` or ``"log"`` (see ``gps.costs.penalty``).
        l1, l2: weights of the l1-like and quadratic terms, >= 0.
        alpha: smoothing constant of the l1-like term, > 0, in m².
        ramp: time ramp, one of ``RAMP_MODES``.
        final_weight: multiplier on the last step's weight, >= 0.
        velocity_weight: weight of 0.5·‖x[ee_point_vel]‖², >= 0; 0 leaves the term out.
    """

    point_weights: tuple[float, ...] | None = None
    penalty: str = "l2_l1"
    l1: float = 0.0
    l2: float = 1.0
    alpha: float = 1e-5
    ramp: str = "constant"
    final_weight: float = 1.0
    velocity_weight: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        common.non_negative_weights("EndEffectorCostConfig.point_weights", self.point_weights)
        require(self.point_weights is None or len(self.point_weights) % 3 == 0,
                f"point_weights must have 3P entries (stacked xyz), got {len(self.point_weights or ())}")
        common.check_penalty_settings(self)
        non_negative("EndEffectorCostConfig.velocity_weight", self.velocity_weight)


class EndEffectorCost:
    """ramp_t · [penalty(d) + 0.5·velocity_weight·‖v‖²], d = x[ee_points], v = x[ee_point_vel].

    The point term is expanded on ``joint_pos`` through the Jacobians J = ∂d/∂q
    (``samples.ee_jacobians``): lx = Jᵀ∇p, lxx = Jᵀ∇²p J. As in the Berkeley code
    this is Gauss–Newton: the kinematics' second derivative is dropped, and
    nothing is put on the ``ee_points`` slice itself (that would count the points twice).
    The velocity term is a plain quadratic on ``ee_point_vel``.
    """

    def __init__(self, config: EndEffectorCostConfig) -> None:
        if not isinstance(config, EndEffectorCostConfig):
            raise TypeError(f"EndEffectorCost needs an EndEffectorCostConfig, got {type(config).__name__}")
        self.config = config

    def evaluate(self, samples: SampleBatch) -> CostExpansion:
        """Value and derivatives at every (n, t) of ``samples``."""
        c = self.config
        N, T, dX, dU = samples.N, samples.T, samples.dX, samples.dU
        J = samples.ee_jacobians
        points, joints, weights = self._slices(samples)
        d = samples.X[..., points]
        value, grad, hess = penalty_expansion(c.penalty, d, weights, c.l1, c.l2, c.alpha)
        ramp = ramp_weights(c.ramp, T, c.final_weight)
        out = common.zero_expansion(N, T, dX, dU)
        out.l[:] = ramp * value
        out.lx[..., joints] = np.einsum("t,ntpq,ntp->ntq", ramp, J, grad)
        out.lxx[..., joints, joints] = np.einsum("t,ntpi,ntpr,ntrj->ntij", ramp, J, hess, J, optimize=True)

        if c.velocity_weight > 0.0:
            vel = common.slice_size(samples.layout, VELOCITY_SLICE, weights.size, f"{POINTS_SLICE!r}")
            v = samples.X[..., vel]
            rw = c.velocity_weight * ramp
            out.l[:] += 0.5 * np.einsum("t,nti,nti->nt", rw, v, v)
            out.lx[..., vel] = np.einsum("t,nti->nti", rw, v)
            idx = np.arange(vel.start, vel.stop)
            out.lxx[:, :, idx, idx] = rw[None, :, None]
        return out

    def value(self, samples: SampleBatch) -> np.ndarray:
        """The value alone at every (n, t) of ``samples``, (N, T): ``evaluate(samples).l`` (the same
        arithmetic; the Jacobians are checked but not used)."""
        c = self.config
        points, _, weights = self._slices(samples)
        ramp = ramp_weights(c.ramp, samples.T, c.final_weight)
        value = ramp * penalty_value(c.penalty, samples.X[..., points], weights, c.l1, c.l2, c.alpha)
        if c.velocity_weight > 0.0:
            vel = common.slice_size(samples.layout, VELOCITY_SLICE, weights.size, f"{POINTS_SLICE!r}")
            v = samples.X[..., vel]
            value += 0.5 * np.einsum("t,nti,nti->nt", c.velocity_weight * ramp, v, v)
        return value

    def _slices(self, samples: SampleBatch) -> tuple[slice, slice, np.ndarray]:
        """The ``ee_points`` and ``joint_pos`` slices and the point weights (3P,), checked against the batch."""
        c = self.config
        J = samples.ee_jacobians
        if J is None:
            raise ValueError("EndEffectorCost needs samples.ee_jacobians; this batch has none")
        points = samples.layout[POINTS_SLICE]
        n_points = points.stop - points.start
        weights = np.ones(n_points) if c.point_weights is None else np.asarray(c.point_weights)
        common.slice_size(samples.layout, POINTS_SLICE, weights.size, "point_weights")
        joints = common.slice_size(samples.layout, JOINTS_SLICE, J.shape[-1], "ee_jacobians' last axis")
        if J.shape[2] != n_points:
            raise ValueError(f"ee_jacobians has {J.shape[2]} rows but state slice {POINTS_SLICE!r} has {n_points}")
        return points, joints, weights
