"""The move to a condition's initial joint angles before the policy takes over.

A deployment starts wherever the robot stands, and the policy was trained from each condition's
own start at rest. The arm is brought there in the same torque interface the policy uses: a
joint-space PD law tracks a minimum-jerk (quintic) path from the measured angles to the start,
then holds the start until the arm has settled. Gravity is the robot's to compensate, as under the
policy, so the law has no gravity term.

Each joint's gains come from its inertia (the mass matrix's diagonal plus the rotor armature) and
one bandwidth ω and damping ratio ζ: K = I ω², D = 2 ζ I ω. A moderate ω keeps the law stable when
the loop misses cycles (the robot then holds the last torque for several milliseconds), which a
stiff law tuned for an exact 1 kHz loop is not.
"""

from __future__ import annotations

import numpy as np

#: Bandwidth (rad/s) and damping ratio of the tracking law.
BANDWIDTH = 15.0
DAMPING_RATIO = 1.0


class StartMotion:
    """A minimum-jerk joint path from ``q_from`` to ``q_to`` and the PD torque that tracks it.

    Args:
        q_from, q_to: joint angles at the ends, rad, (7,).
        inertia: each joint's effective inertia, kg·m², (7,) (diag M(q_to) + armature).
        peak_speed: the fastest joint's peak speed along the path, rad/s (sets the duration).
        min_duration: the shortest path, s.
    """

    def __init__(self, q_from: np.ndarray, q_to: np.ndarray, inertia: np.ndarray, peak_speed: float,
                 min_duration: float = 0.5) -> None:
        self.q_from = np.asarray(q_from, dtype=np.float64)
        self.q_to = np.asarray(q_to, dtype=np.float64)
        inertia = np.asarray(inertia, dtype=np.float64)
        self.stiffness = inertia * BANDWIDTH**2  # N·m/rad
        self.damping = 2.0 * DAMPING_RATIO * inertia * BANDWIDTH  # N·m·s/rad
        # A quintic's peak speed is 15/8 of its mean speed.
        self.duration = max(min_duration, 1.875 * float(np.max(np.abs(self.q_to - self.q_from))) / peak_speed)

    def reference(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Joint angles (rad) and velocities (rad/s) of the path at ``t`` s from its start (held after it)."""
        s = min(max(t / self.duration, 0.0), 1.0)
        blend = s**3 * (10.0 - 15.0 * s + 6.0 * s * s)
        rate = 30.0 * s * s * (1.0 - s) ** 2 / self.duration
        delta = self.q_to - self.q_from
        return self.q_from + blend * delta, rate * delta

    def torque(self, t: float, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """The PD torque toward the path at ``t`` from the measured q (rad) and q̇ (rad/s), N·m, (7,)."""
        q_ref, dq_ref = self.reference(t)
        return self.stiffness * (q_ref - q) + self.damping * (dq_ref - dq)
