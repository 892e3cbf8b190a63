"""Hyperparameters of arm_reach_badmm: BADMM distils the Panda reach into a state MLP policy.

The task, dynamics, trust region, initial controllers, policy network and its linearisation are
arm_reach_mdgps's; BADMM adds its inner loop, the dual step and the ν schedule. Each of the 4 inner
iterations runs an S-step of 500 gradient steps (warm-started), 2000 per iteration in all.
"""

import dataclasses

from gps.algorithms.badmm import BADMMConfig
from hyperparams import arm_reach_mdgps

task = arm_reach_mdgps.task

_mdgps = arm_reach_mdgps.algorithms["mdgps"]

algorithms = {
    "badmm": BADMMConfig(
        dynamics=_mdgps.dynamics,
        lqr=_mdgps.lqr,
        step_size=_mdgps.step_size,
        initial_controller=_mdgps.initial_controller,
        policy=dataclasses.replace(_mdgps.policy, sstep=dataclasses.replace(_mdgps.policy.sstep, iterations=500)),
        policy_linearization=_mdgps.policy_linearization,
        sample_on_policy=False,
        inner_iterations=4,
        initial_policy_weight=0.01,
        policy_weight_growth=2.0,
        min_policy_weight=1e-4,
        max_policy_weight=1e3,
        kl_policy_target=0.5,
        dual_step=0.1,
    ),
}
