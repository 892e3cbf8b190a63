"""The Panda reach task: the agent, its conditions and its cost, built from one typed config."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from agents.panda.conditions import ReachCondition, default_test_conditions
from agents.panda.model import urdf_joint_limits
from agents.panda.reach import PandaReachAgent, PandaReachConfig
from gps.costs import (ActionCost, ActionCostConfig, EndEffectorCost, EndEffectorCostConfig, StateBoundsCost,
                       StateBoundsCostConfig, StateCost, StateCostConfig, WeightedSumCost)
from gps.samples import SampleBatch
from gps.task import Metric


@dataclass(frozen=True)
class ReachTaskConfig:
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
        test_conditions: held-out conditions (targets not seen in training) for ``gps eval``.
        success_distance: a sample succeeds when its tool centre point ends closer than this to
            the target, metres.
    """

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
    test_conditions: tuple[ReachCondition, ...] = field(default_factory=default_test_conditions)
    success_distance: float = 0.05

    def __post_init__(self) -> None:
        if self.samples_per_condition < 1:
            raise ValueError(f"samples_per_condition must be at least 1, got {self.samples_per_condition}")
        if not self.action_weight >= 0:
            raise ValueError(f"action_weight must be non-negative, got {self.action_weight}")
        for name in ("joint_limit_margin", "joint_limit_weight", "joint_centring_weight"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 <= value < float("inf"):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if isinstance(self.success_distance, bool) or not 0 < self.success_distance < float("inf"):
            raise ValueError(f"success_distance must be a positive number of metres, got {self.success_distance!r}")

    def build(self, conditions: str = "train", episodes: int = 1, seed: int = 0,
              initial_joint_noise: float = 0.0) -> "ReachTask":
        """The task on its training conditions, its held-out ``"test"`` conditions, or ``"all"``.

        Args:
            conditions: which set.
            episodes: repeat each condition this many times (condition index = base · episodes + e);
                repeat e > 0 starts at joint angles perturbed by N(0, initial_joint_noise²) rad.
            seed: seeds the perturbations.
            initial_joint_noise: std of the perturbation, rad.
        """
        chosen = {"train": self.agent.conditions, "test": self.test_conditions,
                  "all": self.agent.conditions + self.test_conditions}.get(conditions)
        if chosen is None:
            raise ValueError(f"conditions must be 'train', 'test' or 'all', got {conditions!r}")
        if not chosen:
            raise ValueError("the task defines no test conditions")
        if episodes < 1:
            raise ValueError(f"episodes must be at least 1, got {episodes}")
        if not initial_joint_noise >= 0:
            raise ValueError(f"initial_joint_noise must be non-negative, got {initial_joint_noise}")
        if episodes > 1:
            rng = np.random.default_rng(seed)
            repeated = []
            for condition in chosen:
                repeated.append(condition)
                for _ in range(episodes - 1):
                    qpos = np.asarray(condition.initial_qpos) + initial_joint_noise * rng.standard_normal(7)
                    repeated.append(ReachCondition(tuple(qpos.tolist()), condition.target))
            chosen = tuple(repeated)
        if chosen == self.agent.conditions:
            return ReachTask(self)
        return ReachTask(dataclasses.replace(self, agent=dataclasses.replace(self.agent, conditions=chosen)))


class ReachTask:
    """The task protocol (``gps.task.Task``) for the Panda reach; it renders videos and plots paths."""

    path_label = "end-effector"

    def __init__(self, config: ReachTaskConfig) -> None:
        self.config = config
        self.agent = PandaReachAgent(config.agent)
        self.layout = self.agent.layout
        self.metric_specs = (Metric("final_distance", "final distance", "m", "dist",
                                    threshold=config.success_distance, log_scale=True),)
        self.success_parameters = {"success_distance": config.success_distance}
        self.samples_per_condition = config.samples_per_condition
        self.noise_smoothing = config.agent.noise_smoothing
        self._kinematics = None
        limits = self.agent.torque_limits
        action_weights = tuple(float(w) for w in config.action_weight / limits**2)
        terms = [(ActionCost(ActionCostConfig(weights=action_weights)), 1.0),
                 (EndEffectorCost(config.ee_running), 1.0),
                 (EndEffectorCost(config.ee_final), 1.0)]
        if config.joint_limit_weight > 0:
            lower, upper = urdf_joint_limits()
            terms.append((StateBoundsCost(StateBoundsCostConfig(
                slice_name="joint_pos", lower=tuple(lower.tolist()), upper=tuple(upper.tolist()),
                margin=config.joint_limit_margin, weight=config.joint_limit_weight)), 1.0))
        if config.joint_centring_weight > 0:
            lower, upper = urdf_joint_limits()
            terms.append((StateCost(StateCostConfig(
                slice_name="joint_pos", target=tuple(((lower + upper) / 2).tolist()),
                weights=tuple((4.0 / (upper - lower) ** 2).tolist()), l1=0.0, l2=config.joint_centring_weight)),
                1.0))
        self.cost = WeightedSumCost(terms=tuple(terms))

    def initial_state(self, condition: int) -> np.ndarray:
        return self.agent.initial_state(condition)

    def action_scale(self) -> np.ndarray:
        """Torque limits, N·m, (7,)."""
        return np.asarray(self.agent.torque_limits, dtype=np.float64)

    def action_gains(self, condition: int) -> np.ndarray:
        """Joint acceleration per unit torque at the condition's start, 1/diag(M(q0) + armature), (7,).

        From pinocchio's mass matrix of the same URDF: the guessed double-integrator
        model of the initial LQR controller.
        """
        if self._kinematics is None:
            from agents.panda.kinematics import PandaKinematics

            self._kinematics = PandaKinematics()
        q0 = np.asarray(self.agent.config.conditions[condition].initial_qpos)
        inertia = np.diag(self._kinematics.mass_matrix(q0)) + self.agent.config.joint_armature
        return 1.0 / inertia

    def metrics(self, samples: SampleBatch) -> dict[str, np.ndarray]:
        """``final_distance``: from the tool centre point to the target at the last step, metres, (N,)."""
        return {"final_distance": self.agent.final_distance(samples)}

    def success(self, samples: SampleBatch) -> np.ndarray:
        """The tool centre point ends within ``success_distance`` of the target, bool (N,)."""
        return self.agent.final_distance(samples) < self.config.success_distance

    def target(self, condition: int) -> np.ndarray:
        return np.asarray(self.agent.config.conditions[condition].target, dtype=np.float64)

    @property
    def image_shape(self) -> tuple[int, int, int] | None:
        """(C, H, W) of the camera images the agent renders, or None without a camera."""
        camera = self.config.agent.camera
        return None if camera is None else (3, camera.height, camera.width)

    def write_video(self, batches: list[SampleBatch], conditions: list[int], path: Path,
                    camera: str | None = None, height: int = 240, width: int = 320) -> Path:
        """Render every rollout of ``batches`` offscreen and write them one after another as a video.

        Args:
            batches: rollouts, one batch per entry of ``conditions``.
            conditions: the condition each batch was sampled from.
            path: ``.mp4`` or ``.gif``.
            camera: a camera of the scene (default ``workspace``).
        """
        from agents.panda.model import CAMERA
        from agents.panda.video import write_video

        camera = CAMERA if camera is None else camera
        frames = [self.agent.render_frames(batch.X[n], condition, height=height, width=width, camera=camera)
                  for batch, condition in zip(batches, conditions) for n in range(batch.N)]
        return write_video(np.concatenate(frames), Path(path), fps=1.0 / self.agent.dt)

    def plotted_paths(self, samples: SampleBatch, condition: int) -> np.ndarray:
        """World positions of the centre end-effector point, (N, T, 3), metres."""
        return samples.state("ee_points")[..., 0:3] + self.target(condition)

    def plotted_goal(self, condition: int) -> np.ndarray:
        """The condition's target, (3,), metres."""
        return self.target(condition)
