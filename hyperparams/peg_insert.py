"""Hyperparameters of peg_insert: the Panda puts a peg held in its hand into a hole on a table.

4 training conditions (hole positions at the corners of a 15 × 24 cm patch of the table, the peg
starting vertical, its tip 14 cm straight above the hole's bottom), 8 held-out hole positions at
least 7 cm from every training one. The algorithm is arm_reach's TrajOpt (the contacts with the
hole's walls make the dynamics piecewise, which the GMM prior is there for), with restarts off.

Two departures from arm_reach's cost and step rule, each the fix of a failure seen in the rollouts
(15 iterations × 5 samples; with arm_reach's settings seed 1's condition 2 never reached 100 % and on
seeds 0–2 only 1–3 of the 4 conditions ended there):

* ``joint_velocity_weight``: with the points' cost alone, the C-step learned to swing joints 0 and 2
  through the arm's null space in the last 5 steps (the fitted models promise that the swing moves
  the points, and nothing after the horizon pays for it), which lifted the peg 4 cm out of the hole
  at the very end; over the iterations the same joints drifted by more than 1 rad while the peg sat
  in the hole.
* ``restart_step_mult`` below ``min_step_mult``: a solved condition's multiplier decays (its models
  have nothing left to promise), and the restart then sampled it with the initial exploration again
  (1.7 N·m on the shoulder), which knocked inserted pegs out in the last iterations.

Two other fixes were tried first and are left off, because with these two they change nothing
measurable (seeds 0–2 solved by iterations 3–5 either way): the reach's joint-centring term
(``task.joint_centring_weight``; 1.0 fixed seed 1's drift without the velocity term, but held the peg
tilted and 1–5 cm short of the bottom at the two holes nearest the base) and a 5 times heavier
horizontal error of the peg points (``EndEffectorCostConfig.point_weights``; before the velocity term
pegs settled beside the hole, against the blocks' outer face).
"""

import dataclasses

from agents.panda.peg import PandaPegConfig, PegTaskConfig, default_peg_conditions
from gps.algorithms.pilqr import PILQRConfig
from gps.costs import EndEffectorCostConfig
from gps.traj_opt.path_integral import PathIntegralConfig
from hyperparams import arm_reach

task = PegTaskConfig(
    agent=PandaPegConfig(conditions=default_peg_conditions()),
    ee_running=EndEffectorCostConfig(l1=1.0, l2=10.0, ramp="linear"),
    ee_final=EndEffectorCostConfig(l1=1.0, l2=10.0, ramp="final_only", final_weight=10.0, velocity_weight=1.0),
    joint_velocity_weight=1.0,
)

_traj_opt = arm_reach.algorithms["traj_opt"]
_local = dataclasses.replace(
    _traj_opt.local,
    step_size=dataclasses.replace(_traj_opt.local.step_size,
                                  restart_step_mult=0.5 * _traj_opt.local.step_size.min_step_mult),  # never
)

algorithms = {
    "traj_opt": dataclasses.replace(_traj_opt, local=_local),
    # experiments/peg_insert_pilqr: the same local controllers, with PILQR's PI² correction on the residual.
    "pilqr": PILQRConfig(local=_local, pi2=PathIntegralConfig(min_covariance_scale=1.0)),  # as arm_reach's
}
