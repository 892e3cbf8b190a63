"""Hyperparameters of arm_reach_mdgps: MDGPS distils the Panda reach into a state MLP policy.

The arm and costs are arm_reach's; one policy must reach any target in the workspace, so it trains
on 16 conditions whose targets cover that workspace (farthest-point selection from 400 random
targets, seed 7) and is tested on 8 held-out random targets (seed 1234, ``gps eval --conditions
test``). With 12 or 20 purely random training targets, held-out targets in the workspace's corners
(13–32 cm from the nearest training target) were missed on some seeds (62–75 % held-out success);
covering the corners gave 100 % on seeds 0 and 1. The policy observes the full state — joint angles and
velocities and the end-effector points relative to the target — and never the target itself.
"""

import dataclasses

from agents.panda.conditions import default_test_conditions, spread_reach_conditions
from gps.algorithms.global_policy import FULL_STATE, GlobalPolicyConfig
from gps.algorithms.mdgps import MDGPSConfig
from gps.policy_opt.linearization import PolicyLinearizationConfig
from gps.policy_opt.networks import NetworkConfig
from gps.policy_opt.trainer import SStepConfig
from hyperparams import arm_reach

task = dataclasses.replace(
    arm_reach.task,
    agent=dataclasses.replace(arm_reach.task.agent, conditions=spread_reach_conditions(16, seed=7)),
    test_conditions=default_test_conditions(8),
)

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
