"""Hyperparameters of dmc_finger_turn_hard: dm_control's finger-turn_hard (a two-link planar finger
turns a free spinner until the spinner's tip reaches a target on its circle) as a GPS task.

A contact task: the finger acts on the spinner only by touching it. Conditions are seeds of the
suite's own initialisation (finger and spinner angles, the target's angle); the state is the finger's
joint angles and velocities, the spinner's hinge angle and velocity (``other_pos``, ``other_vel``,
unactuated), the suite's ``dist_to_target`` (the tip's signed distance to the target's surface,
metres) and ``target_position`` (the target relative to the hinge). The suite's reward (1 when the tip
is inside the 3 cm target, 0 elsewhere) has no useful derivatives, so the cost is smooth: an l2 + l1
penalty on ``dist_to_target`` with its minimum where the tip is at the target's centre, a penalty on
the spinner's velocity at the last step (arrive and stay), and a small action cost. Training rollouts
are T = 150 steps (3 s of the suite's 20 s episode); ``gps eval`` reports the suite's return over its
whole 1000-step episode.
"""

from agents.dmc import SuiteAgentConfig, SuiteTaskConfig
from gps.costs import StateCostConfig
from hyperparams import dmc_reacher_hard

#: finger-turn_hard's target radius, metres: the cost's minimum sits at the target's centre.
TARGET_RADIUS = 0.03

task = SuiteTaskConfig(
    agent=SuiteAgentConfig(domain="finger", task="turn_hard", T=150,
                           observations=("dist_to_target", "target_position")),
    state_costs=(
        StateCostConfig(slice_name="dist_to_target", target=(-TARGET_RADIUS,), l1=1.0, l2=100.0, alpha=1e-4,
                        final_weight=10.0),
        StateCostConfig(slice_name="other_vel", target=(0.0,), ramp="final_only", final_weight=10.0),
    ),
)

# The local controllers and the policy of dm_control's reacher (the same suite, a two-link arm).
algorithms = dmc_reacher_hard.algorithms
