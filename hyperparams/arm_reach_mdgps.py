"""Hyperparameters of arm_reach_mdgps: MDGPS or BADMM distils the Panda reach into a state MLP policy.

The arm and costs are arm_reach's; one policy must reach any target in the workspace, so it trains
on 16 conditions whose targets cover that workspace (farthest-point selection from 400 random
targets, seed 7) and is tested on 8 held-out random targets (seed 1234, ``gps eval --conditions
test``). With 12 or 20 purely random training targets, held-out targets in the workspace's corners
(13–32 cm from the nearest training target) were missed on some seeds (62–75 % held-out success);
covering the corners gave 100 % on seeds 0 and 1. The policy observes the full state — joint angles and
velocities and the end-effector points relative to the target — and never the target itself.

``algorithms`` holds ``mdgps`` (experiments/arm_reach_mdgps), ``badmm`` (experiments/arm_reach_badmm)
and arm_reach's ``traj_opt``; MDGPS and BADMM share the local controllers, the policy network and its
linearisation.

BADMM adds its inner loop, the dual step and the ν schedule. The first 3 of the 4 inner iterations
run an S-step of 500 gradient steps (warm-started); the last, whose policy the iteration hands on and
is evaluated, runs FINAL_SSTEP = 1500 steps (as MDGPS per iteration; 3000 was measured no better).
Row weights ν are clipped at twice their median, as in Berkeley GPS's policy_opt, so that conditions
with a large ν do not crowd the others out of the regression. The policy's covariance is per step
(Σ_π,t from the controllers' precisions at t), so the policy–controller KL has no covariance floor
(~0.03 nat per step of ~0.15–0.2, against 4–5 nats with one stationary Σ_π) and ν (one per
condition) follows it: KL_POLICY_TARGET = 0.25 nat per step with a dead band of 1.5 keeps ν between
~0.001 and ~0.6, growing only for the conditions whose controllers stray from the policy. Measured
(bench_mdgps.py, 3 episodes per condition): 100 % training and 100 % held-out success on seeds 0 and
1. With a target of 1.0 the KL (~0.6) sat below the band, ν shrank to ~3e-4 everywhere and seed 1's
controllers drifted from the policy (90 % training, 79 % held-out).
"""

import dataclasses

from agents.panda.conditions import default_test_conditions, spread_reach_conditions
from gps.algorithms.badmm import BADMMConfig
from gps.algorithms.global_policy import GlobalPolicyConfig
from gps.algorithms.mdgps import MDGPSConfig
from gps.policy_opt.networks import NetworkConfig
from gps.policy_opt.trainer import SStepConfig
from hyperparams import arm_reach

FINAL_SSTEP = 1500
KL_POLICY_TARGET = 0.25
MDGPS_MAX_STEP_MULT = 2.0

task = dataclasses.replace(
    arm_reach.task,
    agent=dataclasses.replace(arm_reach.task.agent, conditions=spread_reach_conditions(16, seed=7)),
    test_conditions=default_test_conditions(8),
)

_traj_opt = arm_reach.algorithms["traj_opt"]
#: The local controllers of BADMM (and, with its step multiplier capped, of MDGPS).
LOCAL = dataclasses.replace(
    _traj_opt.local,
    step_size=dataclasses.replace(_traj_opt.local.step_size, base_kl_step=1.0, max_step_mult=10.0),
)
# MDGPS's shared step rule grows the multiplier fivefold whenever the linearised policy improved more
# than the C-step predicted, which is the rule rather than the exception once one policy learns from
# every condition; at 10 (1000 nats per trajectory) the C-step then leaves the region its fitted
# models describe, the controllers fall apart, the multiplier drops tenfold, and so on. Capped at 2
# (200 nats) the controllers converge with the policy instead of oscillating around it.
# Each fitted model is also checked under the linearised policy, the C-step's reference: a model that
# explains its samples can still diverge along the states the policy leads it to (docs/mdgps.md).
_mdgps_local = dataclasses.replace(
    LOCAL, step_size=dataclasses.replace(LOCAL.step_size, max_step_mult=MDGPS_MAX_STEP_MULT),
    dynamics=dataclasses.replace(LOCAL.dynamics, check_under_reference=True))
_policy = GlobalPolicyConfig(
    network=NetworkConfig(hidden=(128, 128)),
    sstep=SStepConfig(batch_size=128, iterations=1500, num_threads=1),
)

algorithms = {
    "mdgps": MDGPSConfig(local=_mdgps_local, policy=_policy),
    "badmm": BADMMConfig(
        local=LOCAL,
        policy=dataclasses.replace(_policy, sstep=dataclasses.replace(_policy.sstep, iterations=500)),
        kl_policy_target=KL_POLICY_TARGET,
        kl_policy_band=1.5,
        final_sstep_iterations=FINAL_SSTEP,
        max_weight_ratio=2.0,
    ),
    "traj_opt": _traj_opt,
}
