"""Hyperparameters of push_block: the Panda pushes a 5 cm block across a table to a goal with a rod.

4 training conditions (12 cm pushes, straight ahead, diagonal and sideways; the pusher starting 3 cm
behind the block at its centre's height), 6 held-out pushes for a policy. The algorithm is
peg_insert's TrajOpt (arm_reach's with restarts off): the block enters the state only through its
points, and its contacts with the pusher (it slides, turns, and the pusher slips along its face)
make the dynamics the fitted models see piecewise and poorly linear.

Cost: the torque cost, a light pusher-to-block term (l1 + l2 on the tip minus the block's centre, the
same weight at every step) and a heavier block-to-goal term on the block's centre (4 times the
pusher's weights, ramped quadratically over the horizon and 10 times heavier at the last step).
"""

import dataclasses

from agents.panda.push import PushTaskConfig
from gps.algorithms.global_policy import GlobalPolicyConfig
from gps.algorithms.pi2 import PI2Config
from gps.algorithms.pilqr import PILQRConfig
from gps.algorithms.pilqr_mdgps import PILQRMDGPSConfig
from gps.policy_opt.networks import NetworkConfig
from gps.policy_opt.trainer import SStepConfig
from gps.traj_opt.path_integral import PathIntegralConfig
from hyperparams import peg_insert

task = PushTaskConfig()  # the task as agents/panda/push.py defines it

_traj_opt = peg_insert.algorithms["traj_opt"]
_local = _traj_opt.local
_pi2 = PathIntegralConfig()
# PILQR's PI² step may shrink the LQR step's covariance to half per iteration, as PI²'s may: measured
# (bench_pilqr.py --algorithms pilqr --seeds 0,1,2,3 --set algorithm.pi2.min_covariance_scale=1.0),
# not shrinking it (what arm_reach needs) keeps the exploration wide and the samples' cost high: mean
# final cost 6.87 against 4.62, mean success 0.74 against 0.97, no seed with every condition at 80 %.
_pilqr_pi2 = _pi2

algorithms = {
    "traj_opt": _traj_opt,
    "pi2": PI2Config(local=_local, pi2=_pi2),
    "pilqr": PILQRConfig(local=_local, pi2=_pilqr_pi2),
    "pilqr_mdgps": PILQRMDGPSConfig(
        local=_local,
        policy=GlobalPolicyConfig(network=NetworkConfig(hidden=(128, 128)),
                                  # 3000 gradient steps per S-step, not arm_reach's and peg_insert's 1500: over
                                  # seeds 0-9 (block cost's last step then at 10) both of gps eval's bars hold on 8 seeds against 7, the worst
                                  # training / held-out success 78 / 61 % against 72 / 56 % (README: PILQR-MDGPS).
                                  sstep=SStepConfig(batch_size=128, iterations=3000, num_threads=1)),
        # Never below the LQR's covariance (the algorithm's default, gps/algorithms/pilqr_mdgps.py): at
        # 0.5 the shrink compounds through the policy (README: PILQR-MDGPS).
        pi2=dataclasses.replace(_pilqr_pi2, min_covariance_scale=1.0),
        # The LQR step follows the policy's improvement (step_rule "policy", the default); under
        # --set algorithm.step_rule=residual it takes ResidualStepConfig's default thresholds.
    ),
}
