"""Hyperparameters of the point-mass task: a known linear system, for smoke tests and tutorials."""

from agents.linear_system import PointMassConfig, PointMassTaskConfig
from gps.algorithms.initial import InitialControllerConfig
from gps.algorithms.traj_opt import TrajOptConfig
from gps.dynamics.prior import DynamicsPriorConfig
from gps.traj_opt.step_size import StepSizeConfig

task = PointMassTaskConfig(
    system=PointMassConfig(dim=2, T=40, dt=0.05, initial_positions=((0.5, -0.3), (-0.4, 0.6))),
    samples_per_condition=5,
)

algorithms = {
    "traj_opt": TrajOptConfig(
        dynamics=DynamicsPriorConfig(max_trajectories=20, max_clusters=4, min_points_per_cluster=40),
        step_size=StepSizeConfig(base_kl_step=2.0),
        initial_controller=InitialControllerConfig(kind="lqr", noise_fraction=0.1),
    ),
}
