"""The first local controllers of a task: LQR on a guessed double integrator, or a PD controller.

Both hold the initial joint configuration; joints are addressed by slices of the state
(``joint_pos``, ``joint_vel``), one joint per action dimension. :func:`initial_controllers` builds
one per condition from a typed config.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from gps.checks import non_negative, positive
from gps.config import Config
from gps.controllers.linear_gaussian import LinearGaussianController
from gps.task import Task
from gps.traj_opt.lqr import homogeneous_cost, lqr_backward


def _joint_indices(x0: np.ndarray, dU: int, joint_pos: slice, joint_vel: slice) -> tuple[np.ndarray, np.ndarray]:
    pos = np.arange(x0.shape[0])[joint_pos]
    vel = np.arange(x0.shape[0])[joint_vel]
    if pos.size != dU or vel.size != dU:
        raise ValueError(f"joint_pos and joint_vel must each select dU={dU} state dimensions, "
                         f"got {pos.size} and {vel.size}")
    if np.intersect1d(pos, vel).size:
        raise ValueError("joint_pos and joint_vel overlap")
    return pos, vel


def _per_joint(value, dU: int, name: str) -> np.ndarray:
    array = np.broadcast_to(np.asarray(value, dtype=np.float64), (dU,)).copy()
    if not (np.isfinite(array).all() and (array > 0).all()):
        raise ValueError(f"{name} must be finite and > 0 per joint, got {value!r}")
    return array


def init_lqr(x0: np.ndarray, dt: float, T: int, dU: int, joint_pos: slice, joint_vel: slice,
             init_gains=1.0, init_var: float = 1.0, stiffness: float = 1.0, stiffness_vel: float = 0.5,
             final_weight: float = 1.0) -> LinearGaussianController:
    """A controller from LQR on a guessed double integrator that holds the initial joint state.

    Model (Berkeley GPS ``init_lqr``/``guess_dynamics``, explicit Euler): per joint j,
    q_{t+1} = q_t + dt q̇_t, q̇_{t+1} = q̇_t + dt g_j u_t with g = ``init_gains``
    (acceleration per unit action); every other state dimension is held constant.
    Cost per step (0.5 zᵀCz + cᵀz, z = [x; u]), all divided by ``init_var``:
    ``stiffness`` (q − q0)², ``stiffness · stiffness_vel`` q̇², g_j² u_j², nothing on
    other state dimensions; the last step's cost is multiplied by ``final_weight``.
    K and k come from the LQR backward pass on this model; the covariance is set
    to Σ_t = init_var · diag(1/g²) exactly (the inverse of the action-cost block,
    i.e. exploration noise of variance init_var in acceleration-per-dt units,
    g_j u_j), rather than Q_uu⁻¹, which would shrink with the value curvature.

    Args:
        x0: initial state, (dX,).
        dt: time step, seconds.
        T: horizon.
        dU: action dimension (one per joint).
        joint_pos, joint_vel: slices of the state holding joint positions and velocities (dU each).
        init_gains: g, scalar or (dU,), > 0.
        init_var: exploration variance (in g·u units), > 0.
        stiffness, stiffness_vel, final_weight: cost weights, > 0.
    Returns:
        a controller with K (T, dU, dX), k (T, dU), cov (T, dU, dU).
    """
    x0 = np.asarray(x0, dtype=np.float64)
    dX = x0.shape[0]
    pos, vel = _joint_indices(x0, dU, joint_pos, joint_vel)
    gains = _per_joint(init_gains, dU, "init_gains")
    for name, value in (("dt", dt), ("init_var", init_var), ("stiffness", stiffness),
                        ("stiffness_vel", stiffness_vel), ("final_weight", final_weight)):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be finite and > 0, got {value!r}")

    A = np.eye(dX)
    A[pos, vel] = dt
    B = np.zeros((dX, dU))
    B[vel, np.arange(dU)] = dt * gains
    F_tilde = np.zeros((1, T, dX + 1, dX + 1 + dU))  # homogeneous layout [x; 1; u], no offset
    F_tilde[0, :, :dX, :dX] = A
    F_tilde[0, :, dX, dX] = 1.0
    F_tilde[0, :, :dX, dX + 1:] = B

    weights = np.zeros(dX + dU)
    weights[pos] = stiffness
    weights[vel] = stiffness * stiffness_vel
    weights[dX:] = gains ** 2
    C = np.broadcast_to(np.diag(weights / init_var), (T, dX + dU, dX + dU)).copy()
    C[-1] *= final_weight
    c = -C @ np.r_[x0, np.zeros(dU)]
    backward = lqr_backward(F_tilde, homogeneous_cost(C, c, dX)[None])
    cov = np.broadcast_to(np.diag(init_var / gains ** 2), (T, dU, dU))
    return LinearGaussianController.from_covariance(backward.controller.K[0], backward.controller.k[0], cov)


def init_pd(x0: np.ndarray, T: int, dU: int, joint_pos: slice, joint_vel: slice, kp=1.0, kd=0.1,
            init_var: float = 1.0) -> LinearGaussianController:
    """The PD controller u = −kp (q − q0) − kd q̇ + ε, ε ~ N(0, init_var · I), constant over t.

    Args:
        x0: initial state, (dX,); q0 = x0[joint_pos].
        T: horizon.
        dU: action dimension (one per joint).
        joint_pos, joint_vel: slices of the state holding joint positions and velocities (dU each).
        kp, kd: gains, scalar or (dU,), > 0 (action per radian, per radian/second).
        init_var: action noise variance, > 0.
    Returns:
        a controller with K (T, dU, dX), k (T, dU), cov (T, dU, dU).
    """
    x0 = np.asarray(x0, dtype=np.float64)
    dX = x0.shape[0]
    pos, vel = _joint_indices(x0, dU, joint_pos, joint_vel)
    kp, kd = _per_joint(kp, dU, "kp"), _per_joint(kd, dU, "kd")
    if not (np.isfinite(init_var) and init_var > 0):
        raise ValueError(f"init_var must be finite and > 0, got {init_var!r}")
    K = np.zeros((dU, dX))
    K[np.arange(dU), pos] = -kp
    K[np.arange(dU), vel] = -kd
    k = kp * x0[pos]
    return LinearGaussianController.from_covariance(np.broadcast_to(K, (T, dU, dX)), np.broadcast_to(k, (T, dU)),
                                                    np.broadcast_to(init_var * np.eye(dU), (T, dU, dU)))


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
