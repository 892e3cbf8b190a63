"""Hyperparameters of the point-mass task: a known linear system, for smoke tests and tutorials."""

from agents.linear_system import PointMassTaskConfig
from gps.algorithms.badmm import BADMMConfig
from gps.algorithms.global_policy import GlobalPolicyConfig
from gps.algorithms.initial import InitialControllerConfig
from gps.algorithms.local_controllers import LocalControllerConfig
from gps.algorithms.mdgps import MDGPSConfig
from gps.algorithms.pi2 import PI2Config
from gps.algorithms.pilqr import PILQRConfig
from gps.algorithms.pilqr_mdgps import PILQRMDGPSConfig
from gps.algorithms.traj_opt import TrajOptConfig
from gps.dynamics.prior import DynamicsPriorConfig
from gps.policy_opt.networks import NetworkConfig
from gps.policy_opt.trainer import SStepConfig
from gps.traj_opt.step_size import StepSizeConfig

task = PointMassTaskConfig()

# The same local controllers for every algorithm.
_local = LocalControllerConfig(
    dynamics=DynamicsPriorConfig(max_clusters=4),
    step_size=StepSizeConfig(base_kl_step=2.0),
    initial_controller=InitialControllerConfig(noise_fraction=0.1),
)
# A small state MLP with short S-steps: the point-mass runs are smoke tests that take seconds.
_policy = GlobalPolicyConfig(network=NetworkConfig(hidden=(32, 32)),
                             observed_state=("joint_pos", "joint_vel"),
                             sstep=SStepConfig(learning_rate=3e-3, iterations=200, num_threads=1))

algorithms = {
    "traj_opt": TrajOptConfig(local=_local),
    "mdgps": MDGPSConfig(local=_local, policy=_policy),
    "badmm": BADMMConfig(local=_local, policy=_policy, inner_iterations=2),
    "pi2": PI2Config(local=_local),
    "pilqr": PILQRConfig(local=_local),
    "pilqr_mdgps": PILQRMDGPSConfig(local=_local, policy=_policy),
}
