"""The protocols between the algorithms and whatever simulates the robot."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from gps.costs.base import Cost
from gps.policy import Policy
from gps.samples import SampleBatch, StateLayout


class Agent(Protocol):
    """Rolls out policies on a robot: MuJoCo here, a fake linear system in tests, a real arm later.

    Sampling goes through ``sample`` alone so that a pool of workers can serve it.
    """

    layout: StateLayout
    dU: int
    T: int
    dt: float  # control period, seconds
    n_conditions: int

    def sample(self, policy: Policy, condition: int, noise: np.ndarray) -> SampleBatch:
        """Roll out ``policy`` N times from ``condition``; ``noise`` is (N, T, dU) standard normal."""
        ...


class Task(Protocol):
    """An agent with its cost and its conditions, as the runner and algorithms see it."""

    agent: Agent
    cost: Cost
    samples_per_condition: int
    noise_smoothing: float  # σ of the temporal noise filter, in control steps

    def initial_state(self, condition: int) -> np.ndarray:
        """The condition's initial state x_0, (dX,)."""
        ...

    def action_scale(self) -> np.ndarray:
        """A per-dimension action scale (dU,) such as torque limits, for initial controllers."""
        ...

    def action_gains(self, condition: int) -> np.ndarray:
        """Acceleration per unit action at the condition's start (dU,): the guessed
        double-integrator model of the initial LQR controller."""
        ...

    def final_distance(self, samples: SampleBatch) -> np.ndarray:
        """Distance in metres from the end effector to the target at the last step, (N,)."""
        ...

    def end_effector_path(self, samples: SampleBatch, condition: int) -> np.ndarray:
        """World positions of the end-effector's centre point, (N, T, 3), metres."""
        ...

    def target(self, condition: int) -> np.ndarray:
        """The condition's target position in the world, (3,), metres."""
        ...
