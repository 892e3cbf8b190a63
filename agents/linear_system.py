"""A known linear system as an agent: a point mass (double integrator) reaching the origin.

It satisfies the same agent and task protocols as the MuJoCo arm, so the whole
loop can be tested in seconds against a system whose dynamics are exact.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from gps.checks import non_negative, not_empty, positive, require
from gps.config import Config
from gps.costs.action import ActionCost, ActionCostConfig
from gps.costs.state import StateCost, StateCostConfig
from gps.costs.sum import WeightedSumCost
from gps.samples import SampleBatch, StateLayout
from gps.plots import DEFAULT_PATH_VIEWS
from gps.task import Metric


@dataclass(frozen=True)
class PointMassConfig(Config):
    """A damped point mass in ``dim`` dimensions: x = [position (m); velocity (m/s)], u = force (N).

    Args:
        dim: spatial dimensions.
        T: steps per episode.
        dt: control period, s.
        mass: kg.
        damping: N·s/m.
        initial_positions: one start position per condition, metres; the target is the origin.
        force_limit: actions are clipped to ±force_limit, N.
    """

    dim: int = 2
    T: int = 40
    dt: float = 0.05
    mass: float = 1.0
    damping: float = 0.5
    initial_positions: tuple[tuple[float, ...], ...] = ((0.5, -0.3), (-0.4, 0.6))
    force_limit: float = 20.0

    def __post_init__(self) -> None:
        super().__post_init__()
        positive("PointMassConfig.dim", self.dim)
        require(self.T >= 2, f"PointMassConfig.T must be at least 2, got {self.T}")
        for name in ("dt", "mass", "force_limit"):
            positive(f"PointMassConfig.{name}", getattr(self, name))
        non_negative("PointMassConfig.damping", self.damping)
        not_empty("PointMassConfig.initial_positions", self.initial_positions)
        for position in self.initial_positions:
            require(len(position) == self.dim, f"initial position {position} does not have {self.dim} coordinates")


class PointMassAgent:
    """Exact discrete-time damped double integrator x_{t+1} = A x_t + B u_t."""

    def __init__(self, config: PointMassConfig) -> None:
        d = config.dim
        self.config = config
        self.layout = StateLayout((("joint_pos", d), ("joint_vel", d)))
        self.dU = d
        self.T = config.T
        self.dt = config.dt
        self.n_conditions = len(config.initial_positions)
        eye = np.eye(d)
        decay = 1.0 - config.damping * config.dt / config.mass
        self.A = np.block([[eye, config.dt * eye], [np.zeros((d, d)), decay * eye]])
        self.B = np.vstack([0.5 * config.dt**2 / config.mass * eye, config.dt / config.mass * eye])

    def initial_state(self, condition: int) -> np.ndarray:
        return np.concatenate([np.asarray(self.config.initial_positions[condition], dtype=float), np.zeros(self.dU)])

    def linearise_dynamics(self, X: np.ndarray, U: np.ndarray, condition: int) -> tuple[np.ndarray, np.ndarray]:
        """The exact dynamics as ``gps.task.LinearisesDynamics``: F_t = [A B], f_t = 0 at every step but
        the last (zero), wherever the expansion point (the clip of ±force_limit is not modelled).

        Returns:
            F (T, dX, dX + dU), f (T, dX).
        """
        T = np.asarray(X).shape[0]
        F = np.zeros((T, 2 * self.dU, 3 * self.dU))
        F[:-1] = np.hstack([self.A, self.B])
        return F, np.zeros((T, 2 * self.dU))

    def sample(self, policy, condition: int, noise: np.ndarray) -> SampleBatch:
        """Roll out ``policy`` for each of the N noise sequences (N, T, dU)."""
        N, T = noise.shape[0], self.T
        X = np.empty((N, T, 2 * self.dU))
        U = np.empty((N, T, self.dU))
        for n in range(N):
            x = self.initial_state(condition)
            for t in range(T):
                u = np.clip(policy.act(t, x, noise[n, t]), -self.config.force_limit, self.config.force_limit)
                X[n, t], U[n, t] = x, u
                x = self.A @ x + self.B @ u
        return SampleBatch(X=X, U=U, noise=noise.copy(), layout=self.layout)


@dataclass(frozen=True)
class PointMassTaskConfig(Config):
    """Task: drive the point mass to the origin and stop there.

    Args:
        system: the point mass.
        samples_per_condition: rollouts per condition per iteration.
        noise_smoothing: σ of the noise's time filter, steps.
        action_weight: weight of 0.5·|u|², 1/N².
        position_weight: weight of the position term (l2 + l1 penalty).
        velocity_weight: weight on the final velocity.
        final_weight: multiplier of the last step's cost.
        success_distance: a sample succeeds when it ends closer than this to the origin, m.
    """

    system: PointMassConfig = PointMassConfig()
    samples_per_condition: int = 5
    noise_smoothing: float = 1.0
    action_weight: float = 1e-3
    position_weight: float = 1.0
    velocity_weight: float = 0.1
    final_weight: float = 10.0
    success_distance: float = 0.05

    def __post_init__(self) -> None:
        super().__post_init__()
        positive("PointMassTaskConfig.samples_per_condition", self.samples_per_condition)
        positive("PointMassTaskConfig.success_distance", self.success_distance)

    def build(self, conditions: str = "train", episodes: int = 1, seed: int = 0,
              initial_joint_noise: float = 0.0) -> "PointMassTask":
        """The task. The point mass has no held-out conditions ("test" and "all" are its training
        ones); ``episodes`` repeats each start, perturbed by N(0, initial_joint_noise²) metres after the first."""
        if conditions not in ("train", "test", "all"):
            raise ValueError(f"conditions must be 'train', 'test' or 'all', got {conditions!r}")
        if episodes < 1:
            raise ValueError(f"episodes must be at least 1, got {episodes}")
        if episodes == 1:
            return PointMassTask(self)
        rng = np.random.default_rng(seed)
        starts = []
        for start in self.system.initial_positions:
            starts.append(start)
            starts += [tuple((np.asarray(start) + initial_joint_noise * rng.standard_normal(len(start))).tolist())
                       for _ in range(episodes - 1)]
        system = dataclasses.replace(self.system, initial_positions=tuple(starts))
        return PointMassTask(dataclasses.replace(self, system=system))


class PointMassTask:
    """The point-mass agent with its cost (the task protocol of ``gps.task``; it plots its paths)."""

    path_label = "point-mass"
    path_views = DEFAULT_PATH_VIEWS
    image_shape = None  # no camera

    def __init__(self, config: PointMassTaskConfig) -> None:
        self.config = config
        self.agent = PointMassAgent(config.system)
        self.layout = self.agent.layout
        self.metric_specs = (Metric("final_distance", "final distance", "m", "dist",
                                    threshold=config.success_distance, log_scale=True),)
        self.success_parameters = {"success_distance": config.success_distance}
        d = config.system.dim
        self.samples_per_condition = config.samples_per_condition
        self.noise_smoothing = config.noise_smoothing
        self.cost = WeightedSumCost(terms=(
            (ActionCost(ActionCostConfig(weights=(config.action_weight,) * d)), 1.0),
            (StateCost(StateCostConfig(slice_name="joint_pos", target=(0.0,) * d, l1=1.0, l2=10.0, alpha=1e-4,
                                       ramp="quadratic", final_weight=config.final_weight)),
             config.position_weight),
            (StateCost(StateCostConfig(slice_name="joint_vel", target=(0.0,) * d, ramp="final_only")),
             config.velocity_weight),
        ))

    def initial_state(self, condition: int) -> np.ndarray:
        return self.agent.initial_state(condition)

    def action_scale(self) -> np.ndarray:
        return np.full(self.agent.dU, self.config.system.force_limit)

    def action_gains(self, condition: int) -> np.ndarray:
        """Acceleration per unit force, 1/mass, (dU,)."""
        return np.full(self.agent.dU, 1.0 / self.config.system.mass)

    def metrics(self, samples: SampleBatch) -> dict[str, np.ndarray]:
        """``final_distance``: distance from the origin at the last step, metres, (N,)."""
        return {"final_distance": _final_distance(samples)}

    def success(self, samples: SampleBatch) -> np.ndarray:
        """The sample ends within ``success_distance`` of the origin, bool (N,)."""
        return _final_distance(samples) < self.config.success_distance

    def plotted_paths(self, samples: SampleBatch, condition: int) -> np.ndarray:
        """The mass's positions, padded with zeros to 3D, (N, T, 3), metres."""
        positions = samples.state("joint_pos")
        path = np.zeros(positions.shape[:2] + (3,))
        path[..., : min(3, positions.shape[-1])] = positions[..., :3]
        return path

    def plotted_goal(self, condition: int) -> np.ndarray:
        """The origin, (3,)."""
        return np.zeros(3)


def _final_distance(samples: SampleBatch) -> np.ndarray:
    """Distance of the mass from the origin at the last step, metres, (N,)."""
    return np.linalg.norm(samples.state("joint_pos")[:, -1], axis=-1)
