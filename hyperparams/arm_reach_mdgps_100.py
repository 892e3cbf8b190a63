"""Hyperparameters of arm_reach_mdgps_100: arm_reach_mdgps at scale, 100 training and 20 held-out targets.

The arm, the costs, the local controllers and the policy are arm_reach_mdgps's. The 100 training
targets cover the reach workspace (farthest-point selection from 400 random targets, seed 7:
neighbouring training targets are 7–13 cm apart, median 8.5 cm). The 20 held-out targets are drawn
from the same distribution (seed 1234) but each at least HELD_OUT_SPACING = 5 cm (the success
distance) from every training target, so that the policy cannot pass a held-out condition by ending
where it ends for a training one: about half of the workspace's random targets lie that far from
the training set.

The policy prior (the mixture that linearises the global policy around the samples) is fitted on
POLICY_PRIOR_POINTS = 8000 of an iteration's 50,000 [x; μ_θ] points, as many as arm_reach_mdgps's 16
conditions give it: fitted on all of them, its first (cold) EM took 42 s of iteration 0's 55 s.

:func:`reach_task` builds the task for any number of conditions (the tests run it with a few); the
conditions are memoised in ``agents.panda.conditions``, so building them (about 1 s of kinematics
for 120) happens once per process however often this file is imported or a run resumed.
"""

import dataclasses

from agents.panda.conditions import random_reach_conditions, spread_reach_conditions
from agents.panda.reach import ReachTaskConfig
from hyperparams import arm_reach_mdgps

TRAINING_CONDITIONS = 100
TEST_CONDITIONS = 20
HELD_OUT_SPACING = 0.05  # metres: the least distance from a held-out target to every training target
POLICY_PRIOR_POINTS = 8000


def reach_task(n_train: int, n_test: int, spacing: float = HELD_OUT_SPACING) -> ReachTaskConfig:
    """arm_reach_mdgps's task with ``n_train`` workspace-covering training targets and ``n_test``
    held-out ones, each at least ``spacing`` metres from every training target."""
    training = spread_reach_conditions(n_train, seed=7)
    return dataclasses.replace(
        arm_reach_mdgps.task,
        agent=dataclasses.replace(arm_reach_mdgps.task.agent, conditions=training),
        test_conditions=random_reach_conditions(n_test, 1234, min_separation=spacing, exclude=training),
    )


task = reach_task(TRAINING_CONDITIONS, TEST_CONDITIONS)
_mdgps = arm_reach_mdgps.algorithms["mdgps"]
# arm_reach_mdgps's settings with its step multiplier's cap of 10 before MDGPS_MAX_STEP_MULT, with
# which the 100 conditions have not been measured.
algorithms = {"mdgps": dataclasses.replace(
    _mdgps, local=arm_reach_mdgps.LOCAL,
    policy_linearization=dataclasses.replace(_mdgps.policy_linearization, max_points=POLICY_PRIOR_POINTS))}
