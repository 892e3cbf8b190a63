"""Hyperparameters of arm_reach_mdgps: MDGPS distils the Panda reach into a state MLP policy.

The task is arm_reach's (4 training conditions, 8 held-out targets for ``gps eval``). The policy
observes the full state — joint angles and velocities and the end-effector points relative to the
target — and learns one controller for all targets.
"""

import dataclasses

from gps.algorithms.global_policy import FULL_STATE, GlobalPolicyConfig
from gps.algorithms.mdgps import MDGPSConfig
from gps.policy_opt.linearization import PolicyLinearizationConfig
from gps.policy_opt.networks import NetworkConfig
from gps.policy_opt.trainer import SStepConfig
from hyperparams import arm_reach

task = arm_reach.task

_traj_opt = arm_reach.algorithms["traj_opt"]

algorithms = {
    "mdgps": MDGPSConfig(
        dynamics=_traj_opt.dynamics,
        lqr=_traj_opt.lqr,
        step_size=dataclasses.replace(_traj_opt.step_size, base_kl_step=1.0, max_step_mult=10.0),
        initial_controller=_traj_opt.initial_controller,
        policy=GlobalPolicyConfig(
            network=NetworkConfig(kind="mlp", hidden=(128, 128)),
            observed_state=FULL_STATE,
            sstep=SStepConfig(learning_rate=1e-3, batch_size=128, iterations=1500, num_threads=1),
        ),
        policy_linearization=PolicyLinearizationConfig(max_clusters=20, min_points_per_cluster=40, strength=1.0),
        sample_on_policy=False,
    ),
    "traj_opt": _traj_opt,
}
