"""Hyperparameters of peg_insert: the Panda puts a peg held in its hand into a hole on a table.

4 training conditions (hole positions at the corners of a 15 × 24 cm patch of the table, the peg
starting vertical, its tip 14 cm straight above the hole's bottom), 8 held-out hole positions at
least 7 cm from every training one. The algorithm is arm_reach's TrajOpt: the
contacts with the hole's walls make the dynamics piecewise, which the GMM prior is there for.
"""

from agents.panda.peg import PandaPegConfig, PegTaskConfig, default_peg_conditions
from gps.costs import EndEffectorCostConfig
from hyperparams import arm_reach

task = PegTaskConfig(
    agent=PandaPegConfig(conditions=default_peg_conditions(), T=100, control_period=0.05, physics_timestep=0.005,
                         noise_smoothing=1.5),
    samples_per_condition=5,
    action_weight=1.0,
    ee_running=EndEffectorCostConfig(l1=1.0, l2=10.0, alpha=1e-5, ramp="linear"),
    ee_final=EndEffectorCostConfig(l1=1.0, l2=10.0, alpha=1e-5, ramp="final_only", final_weight=10.0,
                                   velocity_weight=1.0),
)

algorithms = {"traj_opt": arm_reach.algorithms["traj_opt"]}
