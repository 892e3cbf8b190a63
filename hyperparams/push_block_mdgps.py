"""Hyperparameters of push_block_mdgps: PILQR-MDGPS distils the block push into one state MLP policy.

The arm, block, costs and the 6 held-out pushes are push_block's; one policy must push from any start
to any goal, so it trains on 8 pushes, push_block's 4 and 4 more (``EXTRA_PUSHES``) in the directions
the held-out pushes take and the training ones lacked (forward and to the right from the left of the
table, and from its right edge); every new start is at least 4 cm from every held-out one. The
policy observes the full state — joint angles and velocities, the pusher relative to the block and
the block relative to the goal — and never the goal itself.

``algorithms`` holds ``pilqr_mdgps`` (experiments/push_block_pilqr_mdgps), plain ``mdgps`` with the
same controllers and policy, and push_block's ``traj_opt`` and ``pilqr`` on these 8 pushes.
"""

import dataclasses

from agents.panda.push import TRAINING_PUSHES, push_conditions
from gps.algorithms.mdgps import MDGPSConfig
from hyperparams import push_block

#: (block start, goal), metres: 11.4–11.7 cm pushes.
EXTRA_PUSHES = (((0.50, -0.06), (0.61, -0.03)), ((0.44, 0.06), (0.55, 0.02)),
                ((0.52, 0.12), (0.62, 0.06)), ((0.43, -0.12), (0.53, -0.18)))

task = dataclasses.replace(
    push_block.task,
    agent=dataclasses.replace(push_block.task.agent,
                              conditions=push_conditions(*zip(*(TRAINING_PUSHES + EXTRA_PUSHES)))),
)

algorithms = {name: push_block.algorithms[name] for name in ("pilqr_mdgps", "pilqr", "traj_opt")}
_pilqr_mdgps = algorithms["pilqr_mdgps"]
# Plain MDGPS (its LQR C-step and shared Laplace step rule) on the same controllers and policy, to compare.
algorithms["mdgps"] = MDGPSConfig(local=_pilqr_mdgps.local, policy=_pilqr_mdgps.policy,
                                  policy_linearization=_pilqr_mdgps.policy_linearization)
