"""The Panda reach task: bring the gripper's tool centre point to a target and stay there.

State x (dX = 32): joint angles (7, rad), joint velocities (7, rad/s), the three
end-effector points minus the target (9, metres, world frame) and their
velocities (9, m/s); with ``world_points``, then the same three points in the world frame
(``ee_world_points``, 9, metres). Action u (dU = 7): joint torques (N·m) applied on top of
MuJoCo's exact gravity compensation, clipped to the URDF's effort limits.

A condition is an initial arm configuration and a target (a red, non-colliding
mocap sphere). With a camera configured, every control step is also rendered
(before the action is chosen) and a global policy receives the image and the
joint state instead of the privileged x: the target is only in the image.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from agents.panda.agent import PandaAgentConfig, joint_centring_cost, joint_limit_cost, joint_velocity_cost
from agents.panda.conditions import (ReachCondition, default_reach_conditions, default_test_conditions,
                                     scene_reach_conditions, scene_target_box)
from agents.panda.model import EE_SITES, build_panda_spec, urdf_torque_limits
from agents.panda.target import TARGET_BODY, add_target
from agents.rollout import EpisodeStarts, MujocoAgent, physics_from_spec
from agents.sensors import JointState, SitePoints, WorldSitePoints, point_coordinates
from agents.panda.task import PandaTask, PandaTaskConfig
from gps.checks import condition_index, require
from gps.costs import EndEffectorCostConfig, WeightedSumCost
from gps.samples import SampleBatch
from gps.task import Metric

#: The tool centre point's (x, y, z) within the ``ee_points`` slice (the first of ``EE_SITES``).
TCP = point_coordinates(0)


@dataclass(frozen=True)
class PandaReachConfig(PandaAgentConfig):
    """The Panda of the reach task (see ``PandaAgentConfig`` for the rest).

    Args:
        conditions: the task's conditions (initial arm configuration and target).

    With ``world_points`` the end-effector points' world positions are the slice ``ee_world_points`` (9, m).
    """

    conditions: tuple[ReachCondition, ...] = field(default_factory=default_reach_conditions)


class PandaReachAgent(MujocoAgent):
    """The reach scene (the Panda with its gripper and the target) on the generic MuJoCo rollout.

    Attributes (besides ``MujocoAgent``'s):
        config: the agent's configuration.
        torque_limits: URDF effort limits, N·m, (7,).
    """

    def __init__(self, config: PandaReachConfig | None = None) -> None:
        self.config = config if config is not None else PandaReachConfig()
        spec = build_panda_spec(self.config.scene())
        add_target(spec)
        physics = physics_from_spec(spec)
        model = physics.model.ptr
        if model.nq != 7 or model.nv != 7 or model.nu != 7:
            raise RuntimeError(f"Panda scene must have nq = nv = nu = 7, got {model.nq}, {model.nv}, {model.nu}")
        sites = [name for name, _ in EE_SITES]
        sensors = (JointState(model), SitePoints(model, sites, TARGET_BODY, "ee_points", "ee_point_vel"))
        if self.config.world_points:
            sensors += (WorldSitePoints(model, sites, "ee_world_points"),)
        conditions = self.config.conditions
        starts = EpisodeStarts(qpos=np.array([c.initial_qpos for c in conditions]),  # (M, 7), rad
                               mocap_pos=np.array([c.target for c in conditions])[:, None])  # (M, 1, 3), metres
        self.torque_limits = urdf_torque_limits()
        super().__init__(physics, sensors, starts, self.config.rollout(), self.torque_limits)

    def condition_info(self, condition: int) -> dict:
        """JSON-ready description of a condition: ``initial_qpos`` (7, rad) and ``target`` (3, m)."""
        condition_index(condition, self.n_conditions)
        c = self.config.conditions[condition]
        return {"initial_qpos": list(c.initial_qpos), "target": list(c.target)}


def final_distance(samples: SampleBatch) -> np.ndarray:
    """Distance from the centre end-effector point to the target at the last step, metres, (N,)."""
    return np.linalg.norm(samples.state("ee_points")[:, -1, TCP], axis=-1)


class ReachTask(PandaTask):
    """The task protocol (``gps.task.Task``) for the Panda reach; it renders videos and plots paths."""

    path_label = "end-effector"
    plotted_point = ("ee_points", TCP)

    def __init__(self, config: ReachTaskConfig) -> None:
        super().__init__(config, PandaReachAgent(config.agent))
        self.metric_specs = (Metric("final_distance", "final distance", "m", "dist",
                                    threshold=config.success_distance, log_scale=True),)
        terms = self.arm_cost_terms()
        if config.joint_limit_weight > 0:
            terms.append((joint_limit_cost(config.joint_limit_weight, config.joint_limit_margin), 1.0))
        if config.joint_centring_weight > 0:
            terms.append((joint_centring_cost(config.joint_centring_weight), 1.0))
        if config.joint_velocity_weight > 0:
            terms.append((joint_velocity_cost(config.joint_velocity_weight), 1.0))
        self.cost = WeightedSumCost(terms=tuple(terms))

    def metrics(self, samples: SampleBatch) -> dict[str, np.ndarray]:
        """``final_distance``: from the tool centre point to the target at the last step, metres, (N,)."""
        return {"final_distance": final_distance(samples)}

    def success(self, samples: SampleBatch) -> np.ndarray:
        """The tool centre point ends within ``success_distance`` of the target, bool (N,)."""
        return final_distance(samples) < self.config.success_distance

    def video_goals(self, condition: int) -> list[tuple[tuple[float, ...], float]]:
        """The sphere of ``success_distance`` around the condition's target."""
        return [(tuple(self.agent.config.conditions[condition].target), self.config.success_distance)]

    def random_scenes(self, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
        """``n`` scenes (``gps.task.DrawsScenes``): the target anywhere in ``scene_targets``, the arm part or
        all of the way from a training condition's start to it, aimed up to ``scene_aim_spread`` off it
        (:func:`agents.panda.conditions.scene_reach_conditions` says how they are drawn).

        Returns:
            states (n, dX) (joint velocities 0) and camera images (n, 3, H, W) uint8, rendered as the
            rollouts' are (raises ValueError for a task without a camera).
        """
        if self.config.agent.camera is None:
            raise ValueError("random_scenes renders camera images; the task has no camera (set task.agent.camera)")
        conditions = self.config.agent.conditions
        low, high = scene_target_box(conditions, self.config.scene_targets)
        return self.scene_observations(scene_reach_conditions(conditions, n, seed, low, high,
                                                              self.config.scene_aim_spread))

    def target(self, condition: int) -> np.ndarray:
        """The condition's target position in the world, (3,), metres."""
        return np.asarray(self.agent.config.conditions[condition].target, dtype=np.float64)

    def plotted_goal(self, condition: int) -> np.ndarray:
        """The condition's target, (3,), metres."""
        return self.target(condition)


@dataclass(frozen=True)
class ReachTaskConfig(PandaTaskConfig):
    """Reach a target with the end effector and stay there.

    Args:
        agent: the simulated arm and its conditions.
        samples_per_condition: rollouts per condition per iteration.
        action_weight: scale of the torque cost; joint i's weight is
            ``action_weight / torque_limit_i²`` (1/(N·m)²), so every joint pays the
            same for the same fraction of its limit.
        ee_running: the end-effector cost applied along the trajectory.
        ee_final: the end-effector cost at the last step.
        joint_limit_margin: the joint-limit cost starts this far inside the URDF's position limits, rad.
        joint_limit_weight: w of the joint-limit cost 0.5 w (rad beyond the margin)² per joint and step
            (:class:`gps.costs.StateBoundsCost`); 0 (the default) turns it off. MuJoCo enforces the
            limits as constraints the fitted linear models cannot represent, so a condition can stall
            with a joint against its limit; but the hinge's expansion jumps between iterations as
            samples enter and leave the margin, which the step adaptation reads as model error:
            over arm_reach seeds 0–29 it solved no more seeds and slowed MDGPS and BADMM
            (benchmarks/bench_seeds.py with ``--set task.joint_limit_weight=20``).
        joint_centring_weight: w of 0.5 w Σ_i ((q_i − mid_i) / half-range_i)² per step, the classic
            joint-limit avoidance objective of redundancy resolution: unlike the limit cost it has a
            gradient everywhere, so the C-step sees it before a step carries a joint to its limit.
        joint_velocity_weight: w of 0.5 w Σ_i q̇_i² per step (rad/s): the simulated arm has no speed limit
            but the robot has (libfranka stops a motion beyond it, ``joint_velocity_violation``), and
            a policy trained without this term may reach faster than the robot can move. 0 (the
            default) turns it off; experiments/arm_reach_franka uses it.
        test_conditions: held-out conditions (targets not seen in training) for ``gps eval``.
        success_distance: a sample succeeds when its tool centre point ends closer than this to
            the target, metres.
        scene_targets: the box ((x_min, y_min, z_min), (x_max, y_max, z_max)), metres (world), in
            which :meth:`ReachTask.random_scenes` places the target (a flat box, min = max in z, for
            targets on a table); None: the bounding box of the training targets.
        scene_aim_spread: how far from the target the arm of a random scene may be headed, metres:
            it reaches toward the target moved horizontally by a distance uniform in
            [0, scene_aim_spread] in a uniform direction. With 0 (the default) every scene's arm
            heads for its target, so the arm's pose alone tells where the target is, and a network
            regressed on such scenes can read the target from the arm instead of from the image:
            once a policy's arm settles short of a held-out target, the estimate then says it has
            arrived.
    """

    task_class: ClassVar[type] = ReachTask
    non_negative_fields: ClassVar[tuple[str, ...]] = ("action_weight", "joint_limit_margin", "joint_limit_weight",
                                                       "joint_centring_weight", "scene_aim_spread",
                                                       "joint_velocity_weight")

    agent: PandaReachConfig = field(default_factory=PandaReachConfig)
    samples_per_condition: int = 5
    action_weight: float = 1.0
    ee_running: EndEffectorCostConfig = field(default_factory=lambda: EndEffectorCostConfig(
        l1=0.1, l2=10.0, alpha=1e-5, ramp="linear"))
    ee_final: EndEffectorCostConfig = field(default_factory=lambda: EndEffectorCostConfig(
        l1=1.0, l2=10.0, alpha=1e-5, ramp="final_only", final_weight=10.0, velocity_weight=1.0))
    joint_limit_margin: float = 0.2
    joint_limit_weight: float = 0.0
    joint_centring_weight: float = 0.0
    joint_velocity_weight: float = 0.0
    test_conditions: tuple[ReachCondition, ...] = field(default_factory=default_test_conditions)
    success_distance: float = 0.05
    scene_targets: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None
    scene_aim_spread: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        low, high = self.scene_targets or ((0.0,) * 3, (0.0,) * 3)
        require(all(lo <= hi for lo, hi in zip(low, high)),
                f"scene_targets must be ((x_min, y_min, z_min), (x_max, y_max, z_max)) with min <= max, metres; "
                f"got {self.scene_targets!r}")
