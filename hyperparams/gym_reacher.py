"""Hyperparameters of gym_reacher: gymnasium's ``Reacher-v5`` (a two-link planar arm reaches a target)
as a GPS task, scored by the env's own reward.

Conditions are seeds of the env's own ``reset(seed=…)`` (it draws the arm's start and the target);
the state is the arm's joint angles and velocities, the target's slide joints (``other_pos``,
``other_vel``) and the fingertip minus the target (``fingertip_to_target``, metres). Training
rollouts are the env's whole 50-step episode (1 s).

The cost mirrors the env's reward, −(‖fingertip − target‖ + ‖u‖²) per step: an l1-like penalty
(√(d² + α)) of weight 1 on the distance, a quadratic term for curvature near the target, and the
action cost 0.5 w Σ u_i² with w = 2, which is ‖u‖². ``gps eval`` reports the env's return; its
registered ``reward_threshold`` is −3.75.
"""

from agents.gym_mujoco import GymAgentConfig, GymTaskConfig
from gps.costs import StateCostConfig
from hyperparams import dmc_reacher_hard

task = GymTaskConfig(
    agent=GymAgentConfig(env_id="Reacher-v5", seeds=tuple(range(8)), T=50,
                         points=(("fingertip_to_target", "fingertip", "target"),)),
    action_weight=2.0,
    state_costs=(StateCostConfig(slice_name="fingertip_to_target", target=(0.0,) * 3, l1=1.0, l2=10.0,
                                 alpha=1e-4),),
    success_point="fingertip_to_target",
    success_radius=0.02,
)

# The local controllers and the policy of dm_control's reacher, the same kind of arm (a two-link planar
# reacher): its exploration and its S-step.
algorithms = dmc_reacher_hard.algorithms
