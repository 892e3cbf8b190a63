"""What keeps a deployed command inside the robot's interface: torque limits, the torque-rate limit
and the joint margins at which a deployment stops.

libfranka's torque interface aborts a motion with ``controller_torque_discontinuity`` when the
commanded torque changes faster than 1000 N·m/s (differenced cycle by cycle), and with
``tau_J_range_violation`` beyond a joint's torque range. A policy commands a new torque every
control period (tens of milliseconds) and holds it, so its steps are far steeper than that; the
shaper below moves toward each command no faster than a margin under the limit, every 1 ms cycle.
"""

from __future__ import annotations

import numpy as np


class TorqueShaper:
    """Clips a commanded torque to the joint limits and moves toward it at a bounded rate.

    Args:
        torque_limits: |τ| bound per joint, N·m, (7,).
        max_rate: the bound on |dτ/dt|, N·m/s, applied per 1 ms cycle.
        cycle: the control cycle, s.
        enabled: False passes the clipped command through unshaped (for tests of the robot's reflex only).

    Attributes:
        torque: the last command sent, N·m, (7,); a motion starts from zero, as the robot's rate
            check does.
    """

    def __init__(self, torque_limits: np.ndarray, max_rate: float, cycle: float = 1e-3, enabled: bool = True) -> None:
        self.torque_limits = np.asarray(torque_limits, dtype=np.float64)
        self.max_step = float(max_rate) * cycle  # N·m per cycle
        self.enabled = enabled
        self.torque = np.zeros_like(self.torque_limits)

    def __call__(self, target: np.ndarray) -> np.ndarray:
        """The torque to send this cycle toward ``target`` (7,), N·m."""
        clipped = np.clip(target, -self.torque_limits, self.torque_limits)
        if self.enabled:
            step = np.clip(clipped - self.torque, -self.max_step, self.max_step)
            clipped = self.torque + step
        self.torque = clipped
        return clipped.copy()

    def at_rest(self, tolerance: float = 1e-9) -> bool:
        """Whether the last command is zero on every joint (a motion may end)."""
        return bool(np.all(np.abs(self.torque) <= tolerance))


class JointGuard:
    """The joint-space margins inside which a deployment runs; outside them it stops.

    Args:
        lower, upper: joint position limits, rad, (7,).
        velocity_limits: joint speed limits, rad/s, (7,).
        position_margin: stop this far inside a position limit, rad.
        velocity_fraction: stop above this fraction of a speed limit.
    """

    def __init__(self, lower: np.ndarray, upper: np.ndarray, velocity_limits: np.ndarray,
                 position_margin: float, velocity_fraction: float) -> None:
        self.lower = np.asarray(lower, dtype=np.float64) + position_margin
        self.upper = np.asarray(upper, dtype=np.float64) - position_margin
        self.max_speed = velocity_fraction * np.asarray(velocity_limits, dtype=np.float64)
        self.position_margin = position_margin
        self.velocity_fraction = velocity_fraction

    def breach(self, q: np.ndarray, dq: np.ndarray) -> str | None:
        """Why (q, q̇) is outside the margins (one line naming the joint), or None inside them."""
        low = np.flatnonzero(q < self.lower)
        high = np.flatnonzero(q > self.upper)
        if low.size or high.size:
            joint = int((low if low.size else high)[0])
            return (f"joint {joint + 1} at {q[joint]:.3f} rad is within {self.position_margin:g} rad of its "
                    f"{'lower' if low.size else 'upper'} limit")
        fast = np.flatnonzero(np.abs(dq) > self.max_speed)
        if fast.size:
            joint = int(fast[0])
            return (f"joint {joint + 1} moves at {dq[joint]:.2f} rad/s, above {self.velocity_fraction:.0%} of its "
                    f"{self.max_speed[joint] / self.velocity_fraction:.3f} rad/s limit")
        return None
