"""Hyperparameters of peg_insert: the Panda puts a peg held in its hand into a hole on a table.

4 training conditions (hole positions at the corners of a 15 × 24 cm patch of the table, the peg
starting vertical, its tip 14 cm straight above the hole's bottom), 8 held-out hole positions at
least 7 cm from every training one. The algorithm is arm_reach's TrajOpt (the contacts with the
hole's walls make the dynamics piecewise, which the GMM prior is there for), with restarts off.

What each departure from arm_reach's costs and step rule fixes (15 iterations × 5 samples, seeds
0–2, where with arm_reach's settings some condition never or only briefly stayed at 100 %):

* ``LATERAL``: the peg points' horizontal error weighs 5 times their vertical one. With equal
  weights a peg that came down 4 cm beside the hole, against the blocks' outer face at the table's
  height, cost less than one on the rim 5 cm above the bore's bottom, and conditions settled there.
* ``joint_centring_weight`` (the reach task's term, :func:`agents.panda.agent.joint_centring_cost`):
  the two peg points fix 5 of the 7 joints' degrees of freedom; without it the posture drifted in
  the other two (joints 0 and 2 by more than 1 rad) while the peg sat in the hole. At 1.0 it held
  the peg tilted and 1–5 cm short of the bottom at the two holes nearest the base; 0.1 does not.
* ``joint_velocity_weight``: with the points' cost alone, the C-step learned to swing joints 0 and 2
  in the null space in the last 5 steps (the models promise the swing moves the points; nothing after
  the horizon pays for it), which lifted the peg 4 cm out of the hole at the very end.
* ``restart_step_mult`` below ``min_step_mult``: a solved condition's multiplier decays (its models
  have nothing left to promise), and the restart then sampled it with the initial exploration again
  (1.7 N·m on the shoulder), which knocked inserted pegs out for the last iterations.
"""

import dataclasses

from agents.panda.peg import PandaPegConfig, PegTaskConfig, default_peg_conditions
from gps.costs import EndEffectorCostConfig
from hyperparams import arm_reach

#: Per-coordinate weights of the two peg points' (tip, upper) error: x, y weigh 5 times z.
LATERAL = (5.0, 5.0, 1.0, 5.0, 5.0, 1.0)

task = PegTaskConfig(
    agent=PandaPegConfig(conditions=default_peg_conditions(), T=100, control_period=0.05, physics_timestep=0.005,
                         noise_smoothing=1.5),
    samples_per_condition=5,
    action_weight=1.0,
    ee_running=EndEffectorCostConfig(point_weights=LATERAL, l1=1.0, l2=10.0, alpha=1e-5, ramp="linear"),
    ee_final=EndEffectorCostConfig(point_weights=LATERAL, l1=1.0, l2=10.0, alpha=1e-5, ramp="final_only",
                                   final_weight=10.0, velocity_weight=1.0),
    joint_centring_weight=0.1,
    joint_velocity_weight=1.0,
)

_traj_opt = arm_reach.algorithms["traj_opt"]
_local = dataclasses.replace(
    _traj_opt.local,
    step_size=dataclasses.replace(_traj_opt.local.step_size,
                                  restart_step_mult=0.5 * _traj_opt.local.step_size.min_step_mult),  # never
)

algorithms = {"traj_opt": dataclasses.replace(_traj_opt, local=_local)}
