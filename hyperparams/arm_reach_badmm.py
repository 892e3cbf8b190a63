"""Hyperparameters of arm_reach_badmm: BADMM distils the Panda reach into a state MLP policy.

The task, dynamics, trust region, initial controllers, policy network and its linearisation are
arm_reach_mdgps's; BADMM adds its inner loop, the dual step and the ν schedule. The first 3 of the 4
inner iterations run an S-step of 500 gradient steps (warm-started); the last, whose policy the
iteration hands on and is evaluated, runs FINAL_SSTEP = 1500 steps (as MDGPS per iteration; 3000 was
measured no better). Row weights ν are clipped at twice their median, as in Berkeley GPS's policy_opt,
so that conditions with a large ν do not crowd the others out of the regression.

The policy's covariance is per step (Σ_π,t from the controllers' precisions at t), so the
policy–controller KL has no covariance floor (~0.03 nat per step of ~0.15–0.2, against 4–5 nats with
one stationary Σ_π) and ν (one per condition) follows it: KL_POLICY_TARGET = 0.25 nat per step with
a dead band of 1.5 keeps ν between ~0.001 and ~0.6, growing only for the conditions whose controllers
stray from the policy. Measured (bench_mdgps.py, 3 episodes per condition): 100 % training and 100 %
held-out success on seeds 0 and 1. With a target of 1.0 the KL (~0.6) sat below the band, ν shrank
to ~3e-4 everywhere and seed 1's controllers drifted from the policy (90 % training, 79 % held-out).
"""

import dataclasses

from gps.algorithms.badmm import BADMMConfig
from hyperparams import arm_reach_mdgps

task = arm_reach_mdgps.task

FINAL_SSTEP = 1500
KL_POLICY_TARGET = 0.25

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
        kl_policy_target=KL_POLICY_TARGET,
        kl_policy_band=1.5,
        dual_step=0.1,
        final_sstep_iterations=FINAL_SSTEP,
        max_weight_ratio=2.0,
    ),
}
