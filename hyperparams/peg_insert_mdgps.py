"""Hyperparameters of peg_insert_mdgps: MDGPS distils the peg insertion into one state MLP policy.

The arm, the costs and the local controllers are peg_insert's. One policy must insert the peg into a
hole anywhere on a patch of the table, so it trains on 8 hole positions: peg_insert's 4 corners of a
15 × 24 cm patch plus 4 around it, chosen so that every held-out hole (peg_insert's 8, for
``gps eval --conditions test``) is 6–8 cm from its nearest training hole. The policy observes joint
angles and velocities and the two peg points relative to where they are when inserted (so relative
to the hole), and their velocities, never the hole's position itself.
"""

import dataclasses

from agents.panda.peg_conditions import TRAINING_HOLES, peg_conditions
from gps.algorithms.global_policy import GlobalPolicyConfig
from gps.algorithms.mdgps import MDGPSConfig
from gps.policy_opt.networks import NetworkConfig
from gps.policy_opt.trainer import SStepConfig
from hyperparams import peg_insert

#: Hole (x, y) on the table, metres: peg_insert's 4, then 4 that surround the held-out holes.
HOLES = TRAINING_HOLES + ((0.37, -0.04), (0.57, 0.0), (0.68, 0.07), (0.47, -0.21))
#: The peg's tip starts 14 cm straight above the hole's bottom, as in peg_insert.
START = (0.0, 0.0, 0.14)

task = dataclasses.replace(
    peg_insert.task,
    agent=dataclasses.replace(peg_insert.task.agent, conditions=peg_conditions(HOLES, [START] * len(HOLES))),
)

_traj_opt = peg_insert.algorithms["traj_opt"]

algorithms = {
    "mdgps": MDGPSConfig(
        local=_traj_opt.local,
        policy=GlobalPolicyConfig(network=NetworkConfig(hidden=(128, 128)),
                                  sstep=SStepConfig(batch_size=128, iterations=1500, num_threads=1)),
    ),
    "traj_opt": _traj_opt,
}
