"""Hyperparameters of gym_pusher: gymnasium's ``Pusher-v5`` (a 7-DoF arm pushes a cylinder to a goal)
as a GPS task, scored by the env's own reward.

Conditions are seeds of the env's own ``reset(seed=…)`` (it draws the object's start and keeps the
goal fixed); the state is the arm's joint angles and velocities, the object's and the goal's slide
joints (``other_pos``, ``other_vel``), the arm's tip minus the object (``tip_to_object``) and the
object minus the goal (``object_to_goal``), metres (:mod:`agents.gym_mujoco`). Training rollouts are
the env's whole 100-step episode (5 s).

The cost mirrors the env's reward, −(0.5 ‖tip − object‖ + ‖object − goal‖ + 0.1 ‖u‖²) per step,
with the same three terms made smooth: l1-like penalties (√(d² + α)) of weight 0.5 and 1 on the two
distances, a quadratic term on each for curvature where the l1-like one flattens, and the action cost
0.5 w Σ (u_i / 2)² with w = 0.8, which is 0.1 ‖u‖². ``gps eval`` reports the env's return.

``algorithms`` holds ``traj_opt`` (experiments/gym_pusher: a local controller per training seed) and
``mdgps`` (experiments/gym_pusher_mdgps: one state MLP policy over the training seeds, tested on the
held-out ``test_seeds``).
"""

from agents.gym_mujoco import GymAgentConfig, GymTaskConfig
from gps.algorithms.global_policy import GlobalPolicyConfig
from gps.algorithms.initial import InitialControllerConfig
from gps.algorithms.local_controllers import LocalControllerConfig
from gps.algorithms.mdgps import MDGPSConfig
from gps.algorithms.traj_opt import TrajOptConfig
from gps.costs import StateCostConfig
from gps.dynamics.prior import DynamicsPriorConfig
from gps.policy_opt.networks import NetworkConfig
from gps.policy_opt.trainer import SStepConfig

POINTS = (("tip_to_object", "tips_arm", "object"), ("object_to_goal", "object", "goal"))

task = GymTaskConfig(
    agent=GymAgentConfig(env_id="Pusher-v5", seeds=tuple(range(4)), points=POINTS),
    action_weight=0.8,
    state_costs=(
        StateCostConfig(slice_name="tip_to_object", target=(0.0,) * 3, l1=0.5, alpha=1e-4),
        StateCostConfig(slice_name="object_to_goal", target=(0.0,) * 3, l1=1.0, l2=10.0, alpha=1e-4),
    ),
)

_local = LocalControllerConfig(dynamics=DynamicsPriorConfig(mixture_warm_max_iterations=2),
                               initial_controller=InitialControllerConfig(noise_fraction=0.1))

algorithms = {
    "traj_opt": TrajOptConfig(local=_local),
    "mdgps": MDGPSConfig(local=_local,
                         policy=GlobalPolicyConfig(network=NetworkConfig(hidden=(128, 128)),
                                                   sstep=SStepConfig(batch_size=128, iterations=1500, num_threads=1))),
}
