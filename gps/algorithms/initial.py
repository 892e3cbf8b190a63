"""Building the first local controllers of a task, from a typed config."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from gps.checks import non_negative, positive
from gps.config import Config
from gps.controllers.init import init_lqr, init_pd
from gps.controllers.linear_gaussian import LinearGaussianController
from gps.task import Task


@dataclass(frozen=True)
class InitialControllerConfig(Config):
    """How the first controllers are made.

    Action scales come from the task (torque limits for the arm), so one config fits
    every joint: the initial exploration noise has standard deviation
    ``noise_fraction · action_scale`` per action dimension. The LQR variant's guessed
    double integrator uses the task's ``action_gains`` (for the arm: the inverse joint
    inertias from pinocchio's mass matrix at the start configuration).

    Args:
        kind: ``"lqr"`` (LQR on a guessed double-integrator model holding the initial
            joint state) or ``"pd"`` (a PD controller holding it).
        noise_fraction: exploration std as a fraction of each dimension's action scale.
        stiffness: LQR cost weight on joint-position deviation (``lqr``).
        stiffness_vel: LQR cost weight on joint velocity (``lqr``).
        final_weight: LQR multiplier on the final step's state cost (``lqr``).
        pd_gain_fraction: PD proportional gain per radian as a fraction of the action scale (``pd``).
        pd_damping_ratio: derivative gain as a fraction of the proportional gain, s (``pd``).
    """

    kind: Literal["lqr", "pd"] = "lqr"
    noise_fraction: float = 0.05
    stiffness: float = 1.0
    stiffness_vel: float = 0.5
    final_weight: float = 1.0
    pd_gain_fraction: float = 0.5
    pd_damping_ratio: float = 0.2

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("noise_fraction", "stiffness", "pd_gain_fraction"):
            positive(f"InitialControllerConfig.{name}", getattr(self, name))
        for name in ("stiffness_vel", "final_weight", "pd_damping_ratio"):
            non_negative(f"InitialControllerConfig.{name}", getattr(self, name))


def initial_controllers(config: InitialControllerConfig, task: Task) -> tuple[LinearGaussianController, ...]:
    """One initial controller per condition of ``task``."""
    agent = task.agent
    scale = np.asarray(task.action_scale(), dtype=np.float64)
    joint_pos, joint_vel = agent.layout["joint_pos"], agent.layout["joint_vel"]
    controllers = []
    for condition in range(agent.n_conditions):
        x0 = task.initial_state(condition)
        if config.kind == "lqr":
            gains = np.asarray(task.action_gains(condition), dtype=np.float64)
            holding = init_lqr(x0=x0, dt=agent.dt, T=agent.T, dU=agent.dU, joint_pos=joint_pos,
                               joint_vel=joint_vel, init_gains=gains, init_var=1.0, stiffness=config.stiffness,
                               stiffness_vel=config.stiffness_vel, final_weight=config.final_weight)
        else:
            kp = config.pd_gain_fraction * scale
            holding = init_pd(x0=x0, T=agent.T, dU=agent.dU, joint_pos=joint_pos, joint_vel=joint_vel,
                              kp=kp, kd=config.pd_damping_ratio * kp, init_var=1.0)
        # Exploration is set per action dimension from the task's scale, whatever the gains.
        cov = np.broadcast_to(np.diag((config.noise_fraction * scale) ** 2), holding.cov.shape)
        controller = LinearGaussianController.from_covariance(holding.K, holding.k, cov)
        controllers.append(controller)
    return tuple(controllers)
