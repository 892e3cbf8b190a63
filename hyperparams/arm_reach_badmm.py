"""Hyperparameters of arm_reach_badmm: BADMM distils the Panda reach into a state MLP policy.

The task, dynamics, trust region, initial controllers, policy network and its linearisation are
arm_reach_mdgps's; BADMM adds its inner loop, the dual step and the ν schedule. The first 3 of the 4
inner iterations run an S-step of 500 gradient steps (warm-started); the last, whose policy the
iteration hands on and is evaluated, runs FINAL_SSTEP = 1500 steps (as MDGPS per iteration; 3000 was
measured no better). Row weights ν_t are clipped at twice their median, as in Berkeley GPS's policy_opt, so that steps with a large ν_t do
not crowd the others out of the regression.

The policy–controller KL has a floor of ~4–5 nats per step from the covariances alone (the policy's is
one matrix, the controllers' vary with t), so the ν schedule grows ν by 2 nearly every iteration
(0.01 → ~20 over 15 iterations) whatever kl_policy_target is; that growth is what pulls the
controllers towards what the policy represents. Scheduling on the mean-action part of the KL instead
(``schedule_on_mean_kl``) keeps ν ~0.005 and generalised worse on the held-out targets (measured).
"""

import dataclasses

from gps.algorithms.badmm import BADMMConfig
from hyperparams import arm_reach_mdgps

task = arm_reach_mdgps.task

FINAL_SSTEP = 1500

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
        kl_policy_target=1.0,
        kl_policy_band=1.5,
        dual_step=0.1,
        final_sstep_iterations=FINAL_SSTEP,
        max_weight_ratio=2.0,
    ),
}
