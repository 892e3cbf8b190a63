"""dm_control suite tasks as GPS agents and tasks: the suite's own physics, initialisation and reward.

A condition is a seed of the suite's initialisation: ``suite.load(domain, task,
task_kwargs={"random": seed})`` then ``env.reset()`` places the robot and the target, and every
rollout of the condition starts from exactly that physics state (kept once, restored with MuJoCo's
``mj_setState`` inside the suite's own reset context). A control step is the suite's own:
``task.before_step``, ``control_timestep / physics timestep`` physics steps, ``task.after_step`` — so
a rollout visits exactly the states that ``env.step`` visits with the same (clipped) actions.

State x: ``joint_pos`` and ``joint_vel`` (the actuated joints' qpos and qvel, one per action), then
``other_pos`` and ``other_vel`` where the model has unactuated joints (finger: the spinner's hinge),
then the suite task's observation entries named in the config (reacher: ``to_target``, the finger-to-
target vector in the plane, metres; finger-turn: ``dist_to_target``, the tip's signed distance to the
target's surface). Action u: the actuators' controls, clipped to the suite's action spec.

The cost is not the suite's reward (reacher's is 1 inside the target and 0 elsewhere, which has no
useful derivatives) but a smooth quadratic named in the hyperparameter file (``gps.costs``). The
suite's reward is reported: :meth:`SuiteTask.score_episode` runs a policy through the suite's own
episode (``env.step`` until its last step, 1000 steps for reacher) and sums its reward, the figure
published suite results quote. The training horizon T is usually shorter than that episode: beyond
step T − 1 a policy is asked for its action at step T − 1, i.e. a time-varying linear-Gaussian
controller keeps the gains of its last step and a global (stationary) policy keeps running.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import mujoco
import numpy as np

from agents.errors import SimulationError
from agents.rendering import select_gl_backend
from agents.seeded import SeededAgent, SeededTask, SeededTaskConfig, check_seeds, chosen_seeds, repeated_starts
from gps.checks import condition_index, distinct, non_negative, not_empty, one_of, positive, require
from gps.config import Config
from gps.costs import StateCostConfig
from gps.policy import Policy
from gps.samples import SampleBatch, StateLayout
from gps.task import Metric

#: Per domain: the observation entry that measures the distance the suite rewards, the suite's own
#: success radius read from its model, and whether the entry is a signed distance to the target's surface
#: (then the distance to its centre is the entry plus that radius) rather than a vector to its centre.
#: Reacher: reward 1 when the finger is within target radius + finger radius of the target's centre;
#: finger-turn: when the spinner's tip is within the target's radius.
SUCCESS_DISTANCES = {
    "reacher": ("to_target", lambda physics: float(physics.named.model.geom_size[["target", "finger"], 0].sum()),
                False),
    "finger": ("dist_to_target", lambda physics: float(physics.named.model.site_size["target", 0]), True),
}

_STATE = mujoco.mjtState.mjSTATE_INTEGRATION  # everything mj_step reads: time, qpos, qvel, act, warm start, ctrl...


def _load_suite():
    """``dm_control.suite``, imported after the GL backend is chosen (dm_control reads it once)."""
    select_gl_backend()
    from dm_control import suite

    return suite


@dataclass(frozen=True)
class SuiteAgentConfig(Config):
    """A dm_control suite task rolled out as a GPS agent.

    Args:
        domain, task: the suite's names, e.g. ``"reacher"``, ``"hard"``.
        seeds: one condition per seed of the suite's initialisation (``task_kwargs={"random": seed}``).
        T: control steps per rollout (the training horizon; the suite's episode may be longer).
        noise_smoothing: σ of the Gaussian time filter of the exploration noise, steps.
        observations: the suite task's observation entries appended to the state after qpos and
            qvel, in order (each flattened).
        qpos_offsets: per condition, added to the suite's initial qpos (rad), for perturbed repeats
            of a condition; empty: none.
    """

    domain: str = "reacher"
    task: str = "hard"
    seeds: tuple[int, ...] = tuple(range(8))
    T: int = 100
    noise_smoothing: float = 1.0
    observations: tuple[str, ...] = ("to_target",)
    qpos_offsets: tuple[tuple[float, ...], ...] = ()

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("domain", "task", "seeds"):
            not_empty(f"SuiteAgentConfig.{name}", getattr(self, name))
        check_seeds("SuiteAgentConfig.seeds", self.seeds)
        require(self.T >= 2, f"SuiteAgentConfig.T must be an int >= 2, got {self.T!r}")
        non_negative("SuiteAgentConfig.noise_smoothing", self.noise_smoothing)
        distinct("SuiteAgentConfig.observations", self.observations)
        require(all(self.observations), f"observations must be non-empty names, got {self.observations!r}")
        require(not self.qpos_offsets or len(self.qpos_offsets) == len(self.seeds),
                f"qpos_offsets must be empty or one per seed ({len(self.seeds)}), got {len(self.qpos_offsets)}")


class SuiteAgent(SeededAgent):
    """Rolls out policies on a dm_control suite task, one suite environment per condition.

    Attributes:
        config: the agent's configuration.
        layout: ``joint_pos``, ``joint_vel`` (dU each), ``other_pos``, ``other_vel`` (the unactuated
            joints, if any), then the configured observation entries.
        dU, T: action dimension (the actuators), steps per rollout.
        dt: the suite's control timestep, s.
        n_conditions: number of conditions (seeds).
        action_low, action_high: the suite's action bounds, (dU,); actions are clipped to them.
        environments: the suite environment of each condition (its model holds the condition's
            target); its physics is overwritten by every rollout.
    Raises:
        ValueError: an unknown suite task or observation, or a model the adapter cannot represent
            (actuator activations, or not one actuated hinge/slide joint per action, in order).
    """

    def __init__(self, config: SuiteAgentConfig) -> None:
        suite = _load_suite()
        from dm_control.rl.control import PhysicsError

        self._physics_error = PhysicsError  # what the suite's physics raises on an invalid state
        if (config.domain, config.task) not in suite.ALL_TASKS:
            raise ValueError(f"dm_control suite has no task {config.domain}-{config.task}")
        self.config = config
        self.environments = [suite.load(config.domain, config.task, task_kwargs={"random": seed})
                             for seed in config.seeds]
        physics = self.environments[0].physics
        model = physics.model.ptr
        if model.na:
            raise ValueError(f"{config.domain}-{config.task} has actuator activations, which the state omits")
        if model.nq != model.nv or model.nu > model.nq:
            raise ValueError(f"{config.domain}-{config.task}: the state needs hinge and slide joints only (nq = nv) "
                             f"and the initial controllers one joint per action, got nq={model.nq}, nv={model.nv}, "
                             f"nu={model.nu}")
        if any(len(offset) != model.nq for offset in config.qpos_offsets):
            raise ValueError(f"qpos_offsets must each have nq = {model.nq} entries")
        dofs = model.jnt_dofadr[model.actuator_trnid[:, 0]]
        if (model.actuator_trntype != mujoco.mjtTrn.mjTRN_JOINT).any() or (dofs != np.arange(model.nu)).any():
            raise ValueError(f"{config.domain}-{config.task}: actuator i must drive joint i (the unactuated "
                             "joints after them)")
        spec = self.environments[0].action_spec()
        self.action_low = np.broadcast_to(np.asarray(spec.minimum, dtype=np.float64), spec.shape).copy()
        self.action_high = np.broadcast_to(np.asarray(spec.maximum, dtype=np.float64), spec.shape).copy()
        self.dU = int(model.nu)
        self.T = config.T
        self.dt = float(self.environments[0].control_timestep())
        self._substeps = int(round(self.dt / physics.timestep()))
        self.n_conditions = len(config.seeds)
        observed = self.environments[0].task.get_observation(physics)
        for name in config.observations:
            if name not in observed:
                raise ValueError(f"{config.domain}-{config.task} has no observation {name!r}; it has {list(observed)}")
        unactuated = int(model.nq - model.nu)
        self.layout = StateLayout((("joint_pos", self.dU), ("joint_vel", self.dU))
                                  + ((("other_pos", unactuated), ("other_vel", unactuated)) if unactuated else ())
                                  + tuple((name, int(np.size(observed[name]))) for name in config.observations))
        self.dX = self.layout.dim
        self._observed = [(name, self.layout[name]) for name in config.observations]
        self._starts = [self._start_state(m) for m in range(self.n_conditions)]

    def _start_state(self, condition: int) -> np.ndarray:
        """The suite's initial physics state of a condition (its qpos offset added), as ``mj_getState``."""
        env = self.environments[condition]
        env.reset()
        physics = env.physics
        if self.config.qpos_offsets:
            physics.data.qpos[:] += np.asarray(self.config.qpos_offsets[condition], dtype=np.float64)
            physics.after_reset()
        model, data = physics.model.ptr, physics.data.ptr
        state = np.empty(mujoco.mj_stateSize(model, _STATE))
        mujoco.mj_getState(model, data, state, _STATE)
        return state

    def start_episode(self, condition: int):
        """Put the condition's physics at its initial state, as the suite's ``env.reset()`` leaves it;
        returns the condition's environment."""
        condition_index(condition, self.n_conditions)
        env = self.environments[condition]
        physics = env.physics
        with physics.reset_context():  # mj_resetData, then (on exit) the suite's own forward pass
            mujoco.mj_setState(physics.model.ptr, physics.data.ptr, self._starts[condition], _STATE)
        return env

    def observe(self, env, x: np.ndarray) -> None:
        """Write the state of ``env``'s physics into x (dX,)."""
        physics = env.physics
        self._write_joints(x, physics.data.qpos, physics.data.qvel)
        observation = env.task.get_observation(physics)
        for name, part in self._observed:
            x[part] = np.ravel(observation[name])

    def _write_joints(self, x: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """qpos (nq,) and qvel (nv,) into x: the actuated joints first, the others after."""
        x[self.layout["joint_pos"]], x[self.layout["joint_vel"]] = qpos[:self.dU], qvel[:self.dU]
        if "other_pos" in self.layout.names:
            x[self.layout["other_pos"]], x[self.layout["other_vel"]] = qpos[self.dU:], qvel[self.dU:]

    def qpos_qvel(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The MuJoCo qpos (nq,) and qvel (nv,) a state x (dX,) holds."""
        names = ("joint_pos", "other_pos") if "other_pos" in self.layout.names else ("joint_pos",)
        qpos = np.concatenate([x[self.layout[name]] for name in names])
        qvel = np.concatenate([x[self.layout[name.replace("pos", "vel")]] for name in names])
        return qpos, qvel

    def action_gains(self, condition: int) -> np.ndarray:
        """Joint acceleration per unit action at the condition's start, (dU,): the actuated joint's
        row of M⁻¹ (its mass matrix) times the actuator's moment, through MuJoCo's forward dynamics
        (the change of qacc when action i goes from 0 to its upper bound)."""
        physics = self.start_episode(condition).physics
        model = physics.model.ptr
        data = mujoco.MjData(model)
        mujoco.mj_setState(model, data, self._starts[condition], _STATE)
        data.ctrl[:] = 0.0
        mujoco.mj_forward(model, data)
        rest = data.qacc.copy()
        gains = np.empty(self.dU)
        for i in range(self.dU):  # dU forward passes of a small model
            data.ctrl[:] = 0.0
            data.ctrl[i] = self.action_high[i]
            mujoco.mj_forward(model, data)
            gains[i] = (data.qacc[i] - rest[i]) / self.action_high[i]
        return gains

    def apply_action(self, env, u: np.ndarray, out: np.ndarray, condition: int, n: int, t: int) -> None:
        """One suite control step: clip u (dU,) to the action bounds into ``out`` (dU,) and step.

        Raises:
            SimulationError: a non-finite action, or the suite's physics reports an invalid state.
        """
        np.clip(u, self.action_low, self.action_high, out=out)
        if not np.isfinite(out).all():
            raise SimulationError(f"condition {condition}, sample {n}, step {t}: the policy returned a non-finite action {u}")
        physics = env.physics
        try:
            env.task.before_step(out, physics)
            physics.step(self._substeps)
            env.task.after_step(physics)
        except self._physics_error as error:
            raise SimulationError(f"condition {condition}, sample {n}, step {t}: simulation blew up ({error})") from None

    def suite_episode(self, policy: Policy, condition: int) -> tuple[float, float, int]:
        """Run ``policy`` without noise through the suite's own episode from ``condition``.

        A fresh suite environment of the condition's seed is reset (the suite's initialisation, the
        condition's qpos offset added) and stepped with ``env.step`` until the suite ends the
        episode; the policy is asked for step min(t, T − 1) (see the module docstring).

        Returns:
            the suite's return (the sum of its rewards), the reward of its last step, and the number
            of steps.
        """
        condition_index(condition, self.n_conditions)
        env = _load_suite().load(self.config.domain, self.config.task,
                                 task_kwargs={"random": self.config.seeds[condition]})
        step = env.reset()
        if self.config.qpos_offsets:
            env.physics.data.qpos[:] += np.asarray(self.config.qpos_offsets[condition], dtype=np.float64)
            env.physics.after_reset()
        x, u, zero = np.empty(self.dX), np.empty(self.dU), np.zeros(self.dU)
        total, t = 0.0, 0
        while not step.last():  # the suite decides when its episode ends
            self.observe(env, x)
            np.clip(policy.act(min(t, self.T - 1), x, zero), self.action_low, self.action_high, out=u)
            step = env.step(u)
            total += float(step.reward)
            t += 1
        return total, float(step.reward), t


def _default_state_costs() -> tuple[StateCostConfig, ...]:
    return (StateCostConfig(slice_name="to_target", target=(0.0, 0.0), l1=1.0, l2=10.0, alpha=1e-4),)


@dataclass(frozen=True)
class SuiteTaskConfig(SeededTaskConfig):
    """A dm_control suite task for GPS: its conditions, a smooth cost and the suite's success test.

    Args:
        agent: the suite task, its training seeds and the training horizon.
        test_seeds: held-out seeds for ``gps eval --conditions test``.
        samples_per_condition: rollouts per condition per iteration.
        action_weight: w of the action cost 0.5 w Σ_i (u_i / bound_i)² per step.
        state_costs: the state terms of the cost (``gps.costs.StateCost``), summed.
        bounds_costs: soft bounds on state slices (``gps.costs.StateBoundsCost``), e.g. to keep a
            joint off its limit, which the simulator enforces as a constraint the fitted linear
            models cannot represent.
        success_radius: a sample succeeds when the norm of the domain's distance observation
            (``SUCCESS_DISTANCES``) is at most this at the last step, metres; None: the suite's own
            radius (where its reward is 1).
    """

    agent: SuiteAgentConfig = field(default_factory=SuiteAgentConfig)
    state_costs: tuple[StateCostConfig, ...] = field(default_factory=_default_state_costs)
    success_radius: float | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        positive("SuiteTaskConfig.success_radius", self.success_radius)
        one_of("the suite domain (the success test)", self.agent.domain, SUCCESS_DISTANCES)

    def build(self, conditions: str = "train", episodes: int = 1, seed: int = 0,
              initial_joint_noise: float = 0.0) -> "SuiteTask":
        """The task on its training seeds, its held-out ``"test"`` seeds or ``"all"``; each repeated
        ``episodes`` times (condition index = base · episodes + e), repeat e > 0 starting at the
        suite's initial qpos perturbed by N(0, initial_joint_noise²) rad, drawn from ``seed``."""
        seeds = chosen_seeds(self.agent.seeds, self.test_seeds, conditions, episodes, initial_joint_noise)
        if episodes == 1 and seeds == self.agent.seeds:
            return SuiteTask(self)
        model = _load_suite().load(self.agent.domain, self.agent.task).physics.model if episodes > 1 else None
        nq, nu = (model.nq, model.nu) if model is not None else (0, 0)
        # the actuated joints are perturbed (reacher: every joint; finger: not the spinner)
        seeds, offsets = repeated_starts(seeds, episodes, seed, initial_joint_noise, nq, np.arange(nu))
        agent = dataclasses.replace(self.agent, seeds=seeds, qpos_offsets=offsets)
        return SuiteTask(dataclasses.replace(self, agent=agent))


class SuiteTask(SeededTask):
    """The task protocol (``gps.task.Task``) for a suite task; it scores the suite's own episodes
    (``gps.task.ScoresEpisodes``).

    Attributes (besides the protocol's):
        success_radius: the success test's radius, metres.
    """

    def __init__(self, config: SuiteTaskConfig) -> None:
        super().__init__(config, SuiteAgent(config.agent))
        self._distance, suite_radius, self._signed = SUCCESS_DISTANCES[config.agent.domain]
        self._target_radius = suite_radius(self.agent.environments[0].physics)
        self.success_radius = self._target_radius if config.success_radius is None else config.success_radius
        self.success_parameters = {"success_radius": self.success_radius}
        self.metric_specs = (Metric("final_distance", "final distance", "m", "dist", threshold=self.success_radius,
                                    log_scale=True),)
        self.episode_metric_specs = (Metric("suite_return", "suite return", "", "return"),
                                     Metric("suite_final_reward", "suite reward at the episode's last step", "",
                                            "last reward"))

    def final_distances(self, samples: SampleBatch) -> np.ndarray:
        """The distance the suite rewards at the last step, metres, (N,): the norm of the domain's
        distance observation, or for a signed surface distance the distance to the target's centre."""
        final = samples.state(self._distance)[:, -1]
        return final[:, 0] + self._target_radius if self._signed else np.linalg.norm(final, axis=-1)

    def metrics(self, samples: SampleBatch) -> dict[str, np.ndarray]:
        """``final_distance``: e.g. reacher's finger-to-target distance at the last step, metres, (N,)."""
        return {"final_distance": self.final_distances(samples)}

    def success(self, samples: SampleBatch) -> np.ndarray:
        """The last step is where the suite rewards (within ``success_radius``), bool (N,)."""
        return self.final_distances(samples) <= self.success_radius

    def check_video(self, camera: str | None, height: int = 240, width: int = 320) -> None:
        """ValueError unless ``camera`` (None: the suite's first camera) is one of the suite model's and
        the size fits its offscreen buffer."""
        self._video_camera(camera)
        model = self.agent.environments[0].physics.model.ptr
        buffer = (model.vis.global_.offwidth, model.vis.global_.offheight)
        if width > buffer[0] or height > buffer[1]:
            raise ValueError(f"a {width}x{height} video exceeds the suite model's offscreen buffer of "
                             f"{buffer[0]}x{buffer[1]} pixels")

    def _video_camera(self, camera: str | None) -> int:
        model = self.agent.environments[0].physics.model.ptr
        names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam)]
        if camera is None:
            return 0 if model.ncam else -1  # -1: the free camera
        if camera not in names:
            raise ValueError(f"camera {camera!r} is not in the suite model; its cameras are {names}")
        return names.index(camera)

    def write_video(self, batches: list[SampleBatch], conditions: list[int], path, camera: str | None = None,
                    height: int = 240, width: int = 320, captions: list | None = None, layout: str = "sequence"):
        """Replay every rollout's joint positions and velocities in its condition's suite physics and
        draw it with the suite's own ``physics.render`` (:func:`agents.video.write_clips`)."""
        from agents.video import Caption, write_clips

        camera_id = self._video_camera(camera)
        clips = []
        for batch, condition in zip(batches, conditions):
            physics = self.agent.environments[condition].physics
            for n in range(batch.N):
                frames = np.empty((batch.T, height, width, 3), dtype=np.uint8)
                for t in range(batch.T):
                    with physics.reset_context():  # the suite's forward pass on exit
                        physics.data.qpos[:], physics.data.qvel[:] = self.agent.qpos_qvel(batch.X[n, t])
                    frames[t] = physics.render(height=height, width=width, camera_id=camera_id)
                clips.append(frames)
        captions = None if captions is None else [Caption(*c) for c in captions]
        return write_clips(clips, path, 1.0 / self.agent.dt, captions=captions, layout=layout)

    def score_episode(self, policy: Policy, condition: int) -> dict[str, float]:
        """The suite's own episode from ``condition`` (see :meth:`SuiteAgent.suite_episode`):
        ``suite_return`` (the sum of its rewards) and ``suite_final_reward``."""
        total, last, _ = self.agent.suite_episode(policy, condition)
        return {"suite_return": total, "suite_final_reward": last}
