"""Hyperparameters of arm_reach: a torque-controlled 7-DoF Panda reaching 4 targets.

Every value is typed and validated when this file is imported; an experiment's
``[set]`` table or ``gps run --set`` overrides them by dotted key, e.g.
``task.samples_per_condition`` or ``algorithm.local.step_size.base_kl_step``.
"""

from agents.panda.conditions import default_reach_conditions
from agents.panda.reach import PandaReachConfig, ReachTaskConfig
from gps.algorithms.initial import InitialControllerConfig
from gps.algorithms.local_controllers import LocalControllerConfig
from gps.algorithms.pilqr import PILQRConfig
from gps.algorithms.traj_opt import TrajOptConfig
from gps.costs import EndEffectorCostConfig
from gps.dynamics.prior import DynamicsPriorConfig
from gps.traj_opt.path_integral import PathIntegralConfig

CENTRE_POINT_ONLY = (1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

task = ReachTaskConfig(
    agent=PandaReachConfig(conditions=default_reach_conditions()),
    # The three end-effector points are all measured from the one target position, so only the
    # centre point (the tool centre point) is drawn to it; the others would pull it 2-3 cm off.
    ee_running=EndEffectorCostConfig(point_weights=CENTRE_POINT_ONLY, l1=0.1, l2=10.0, ramp="linear"),
    ee_final=EndEffectorCostConfig(point_weights=CENTRE_POINT_ONLY, l1=1.0, l2=10.0, ramp="final_only",
                                   final_weight=10.0, velocity_weight=1.0),
    # A point target fixes 3 of the arm's 7 degrees of freedom; without a posture term the arm can
    # drift through its null space into a twisted configuration (joint 0 past 2 rad, joint 2 past
    # -1.9 rad) from which the local models' steps no longer bring the tool to the target (arm_reach
    # seed 16, condition 3 stalled at 12 cm). Weight 1.0 also fixes that but pulls a few conditions'
    # optimum 6-7 cm off for several iterations.
    joint_centring_weight=0.3,
)

algorithms = {
    "traj_opt": TrajOptConfig(
        local=LocalControllerConfig(dynamics=DynamicsPriorConfig(mixture_warm_max_iterations=2),
                                    initial_controller=InitialControllerConfig(noise_fraction=0.02)),
    ),
}
# PILQR on the same local controllers (experiments/arm_reach_pilqr): the LQR step of TrajOpt plus a
# PI² correction on the cost the fitted model mispredicts (the reference's residual thresholds). The
# PI² step may widen the LQR's covariance but not shrink it: with min_covariance_scale 0.5, seed 0's
# condition 0 stalled at 21 cm (too little exploration for its models); with 1 it ends at 0.7 cm.
algorithms["pilqr"] = PILQRConfig(local=algorithms["traj_opt"].local, pi2=PathIntegralConfig(min_covariance_scale=1.0))
