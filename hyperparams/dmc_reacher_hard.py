"""Hyperparameters of dmc_reacher_hard: dm_control's reacher-hard (a two-link planar arm) as a GPS task.

Conditions are seeds of the suite's own initialisation (arm angles and target position); the state
is qpos, qvel and the suite's ``to_target`` observation (target minus finger, metres). The suite's
reward (1 within 2.5 cm of the target's centre, 0 elsewhere) has no useful derivatives, so the cost
is smooth: an l2 + l1 penalty on ``to_target`` at every step (the l1-like term keeps pulling at the
last centimetres, where the quadratic flattens), a penalty on the joint velocities at the last step
(arrive at rest, so that the arm stays in the target after the training horizon), and a small
action cost. Training rollouts are T = 100 steps (2 s of the suite's 20 s episode, which is plenty
to reach); ``gps eval`` reports the suite's return over its whole 1000-step episode.

``algorithms`` holds ``traj_opt`` (experiments/dmc_reacher_hard, 8 training seeds) and ``mdgps``
(experiments/dmc_reacher_hard_mdgps: a state MLP over 48 training seeds, tested on the 32 held-out
``test_seeds``). One policy must reach any target from any start, a 4-dimensional space of
conditions: on held-out seeds (seed 0) 16 training seeds gave 50 % success, 32 gave 75 %, 48 give 88 %.

The cost's weights were chosen on experiments/dmc_reacher_hard seed 0: with an action weight of
0.01–0.1 the local controllers saturate the actions (the clipped actions carry no exploration, and
the models fitted through them steer poorly) and one condition (a 200° swing of the shoulder) wobbled
3–4 cm around its target; without the wrist bound it stalled against the wrist's limit.
"""

from agents.dmc import SuiteAgentConfig, SuiteTaskConfig
from gps.algorithms.global_policy import GlobalPolicyConfig
from gps.algorithms.initial import InitialControllerConfig
from gps.algorithms.local_controllers import LocalControllerConfig
from gps.algorithms.mdgps import MDGPSConfig
from gps.algorithms.traj_opt import TrajOptConfig
from gps.costs import StateBoundsCostConfig, StateCostConfig
from gps.dynamics.prior import DynamicsPriorConfig
from gps.policy_opt.trainer import SStepConfig

#: reacher's wrist range, ±160°, rad (the shoulder turns freely).
WRIST_LIMIT = 2.7925268

task = SuiteTaskConfig(
    agent=SuiteAgentConfig(seeds=tuple(range(8))),
    test_seeds=tuple(range(1000, 1032)),
    action_weight=1.0,
    state_costs=(
        StateCostConfig(slice_name="to_target", target=(0.0, 0.0), l1=1.0, l2=100.0, alpha=1e-4, final_weight=10.0),
        StateCostConfig(slice_name="joint_vel", target=(0.0, 0.0), ramp="final_only", final_weight=10.0),
    ),
    bounds_costs=(StateBoundsCostConfig(slice_name="joint_pos", lower=(-1e3, -WRIST_LIMIT), upper=(1e3, WRIST_LIMIT),
                                        margin=0.35, weight=10.0),),
)

_local = LocalControllerConfig(dynamics=DynamicsPriorConfig(mixture_warm_max_iterations=2),
                               initial_controller=InitialControllerConfig(noise_fraction=0.3))

algorithms = {
    "traj_opt": TrajOptConfig(local=_local),
    "mdgps": MDGPSConfig(local=_local,
                         policy=GlobalPolicyConfig(sstep=SStepConfig(batch_size=128, iterations=1000, num_threads=1))),
}
