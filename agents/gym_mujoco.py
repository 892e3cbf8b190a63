"""gymnasium's MuJoCo environments as GPS agents and tasks: the env's own model, reset, step and reward.

A condition is a seed of the env's own ``reset(seed=…)``, which places the arm, the objects and the
goal; its MuJoCo state right after that reset is kept once, and every rollout of the condition
restores exactly that state (``mj_setState``, then ``mj_forward`` as the env's own ``set_state``
does) and steps the env's own ``step``. The same actions therefore visit the same states, bit for
bit, as ``env.reset(seed=…)`` followed by ``env.step`` (tests/test_gym_mujoco.py checks it).

State x: ``joint_pos`` and ``joint_vel`` (the actuated joints' qpos and qvel, one per action, in
actuator order), ``other_pos`` and ``other_vel`` (the rest of qpos and qvel: for Pusher the
object's and the goal's slide joints, for Reacher the target's), then one entry per point the
hyperparameter file names: body A's position minus body B's, metres, world frame (Pusher:
``tip_to_object``, ``object_to_goal``). Action u: the actuators' controls, clipped to the env's
action space.

The cost is a smooth cost named in the hyperparameter file (``gps.costs``), typically mirroring the
env's reward terms. The env's own figures are reported: :meth:`GymTask.score_episode` runs a policy
through the env's registered episode (``gymnasium.make``, its time limit) and sums its reward, the
return benchmark tables quote. A policy is asked for step min(t, T − 1) past the training horizon.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import mujoco
import numpy as np

from agents.errors import SimulationError
from agents.seeded import SeededAgent, SeededTask, SeededTaskConfig, check_seeds, chosen_seeds, repeated_starts
from gps.checks import condition_index, distinct, non_negative, not_empty, positive, require
from gps.config import Config
from gps.policy import Policy
from gps.samples import SampleBatch, StateLayout
from gps.task import Metric

_STATE = mujoco.mjtState.mjSTATE_INTEGRATION  # everything mj_step reads: time, qpos, qvel, act, warm start, ctrl...


def _make(env_id: str):
    """``gymnasium.make(env_id)``: the env with its registered wrappers (time limit), or ValueError."""
    import gymnasium

    try:
        return gymnasium.make(env_id)
    except gymnasium.error.Error as error:
        raise ValueError(f"gymnasium cannot make {env_id!r}: {error}") from None


@dataclass(frozen=True)
class GymAgentConfig(Config):
    """A gymnasium MuJoCo env as a GPS agent.

    Args:
        env_id: the registered id, e.g. ``"Pusher-v5"``.
        seeds: one condition per seed of the env's ``reset(seed=…)``.
        T: control steps per training rollout (the env's episode may be longer).
        noise_smoothing: σ of the Gaussian time filter of the exploration noise, steps.
        points: ``(name, body_a, body_b)``: a state entry ``name`` holding body_a's position minus
            body_b's (MuJoCo's ``xpos``, metres, world frame).
        qpos_offsets: per condition, added to qpos after the env's reset (rad or m), for perturbed
            repeats of a seed (``GymTaskConfig.build``); empty: none.
    """

    env_id: str
    seeds: tuple[int, ...] = tuple(range(8))
    T: int = 100
    noise_smoothing: float = 1.0
    points: tuple[tuple[str, str, str], ...] = ()
    qpos_offsets: tuple[tuple[float, ...], ...] = ()

    def __post_init__(self) -> None:
        super().__post_init__()
        not_empty("GymAgentConfig.env_id", self.env_id)
        not_empty("GymAgentConfig.seeds", self.seeds)
        check_seeds("GymAgentConfig.seeds", self.seeds)
        require(self.T >= 2, f"GymAgentConfig.T must be at least 2, got {self.T}")
        non_negative("GymAgentConfig.noise_smoothing", self.noise_smoothing)
        distinct("GymAgentConfig.points' names", [name for name, _, _ in self.points])
        require(not self.qpos_offsets or len(self.qpos_offsets) == len(self.seeds),
                f"qpos_offsets must be empty or one per seed ({len(self.seeds)}), got {len(self.qpos_offsets)}")


class GymAgent(SeededAgent):
    """Rolls out policies on a gymnasium MuJoCo env: one env, its state restored per rollout.

    Attributes:
        config: the agent's configuration.
        env: the unwrapped gymnasium env whose ``step`` every rollout calls.
        layout: ``joint_pos``, ``joint_vel`` (dU each), ``other_pos``, ``other_vel``, then the points.
        dU, T, dX: action dimension (the actuators), steps per rollout, state dimension.
        dt: the env's control period, s (``frame_skip`` physics steps).
        n_conditions: number of conditions (seeds).
        action_low, action_high: the env's action bounds, (dU,); actions are clipped to them.
        actuated_qpos, actuated_dofs: the driven joints' qpos and qvel indices, in actuator order;
        other_qpos, other_dofs: the rest of qpos and qvel.
    Raises:
        ValueError: an unknown env or body, or a model the adapter cannot represent (activations, or
            an actuator that does not drive a hinge or slide joint of its own).
    """

    def __init__(self, config: GymAgentConfig) -> None:
        self.config = config
        self.env = _make(config.env_id).unwrapped
        model = self.env.model
        if not isinstance(model, mujoco.MjModel):
            raise ValueError(f"{config.env_id} is not a MuJoCo env")
        if model.na:
            raise ValueError(f"{config.env_id} has actuator activations, which the state omits")
        joints = model.actuator_trnid[:, 0]
        kinds = model.jnt_type[joints]
        if (model.actuator_trntype != mujoco.mjtTrn.mjTRN_JOINT).any() or len(set(joints)) != model.nu or not np.isin(
                kinds, (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE)).all():
            raise ValueError(f"{config.env_id}: every actuator must drive a hinge or slide joint of its own")
        self.actuated_qpos = model.jnt_qposadr[joints]
        self.actuated_dofs = model.jnt_dofadr[joints]
        self.other_qpos = np.setdiff1d(np.arange(model.nq), self.actuated_qpos)
        self.other_dofs = np.setdiff1d(np.arange(model.nv), self.actuated_dofs)
        self._bodies = [(name, self._body(a), self._body(b)) for name, a, b in config.points]
        if any(len(offset) != model.nq for offset in config.qpos_offsets):
            raise ValueError(f"qpos_offsets must each have nq = {model.nq} entries")
        space = self.env.action_space
        self.action_low = np.asarray(space.low, dtype=np.float64)
        self.action_high = np.asarray(space.high, dtype=np.float64)
        self.dU, self.T = int(model.nu), config.T
        self.dt = float(self.env.dt)
        self.n_conditions = len(config.seeds)
        self.layout = StateLayout((("joint_pos", self.dU), ("joint_vel", self.dU),
                                   ("other_pos", len(self.other_qpos)), ("other_vel", len(self.other_dofs)))
                                  + tuple((name, 3) for name, _, _ in config.points))
        self.dX = self.layout.dim
        self._starts = [self._start_state(m) for m in range(self.n_conditions)]

    def _body(self, name: str) -> int:
        index = mujoco.mj_name2id(self.env.model, mujoco.mjtObj.mjOBJ_BODY, name)
        if index < 0:
            bodies = [mujoco.mj_id2name(self.env.model, mujoco.mjtObj.mjOBJ_BODY, i) for i in range(self.env.model.nbody)]
            raise ValueError(f"{self.config.env_id} has no body {name!r}; it has {bodies}")
        return index

    def _start_state(self, condition: int) -> np.ndarray:
        """The env's state right after ``reset(seed=seeds[condition])`` (its qpos offset added)."""
        reset(self.env, self.config.seeds[condition], self.config.qpos_offsets[condition] if self.config.qpos_offsets
              else None)
        state = np.empty(mujoco.mj_stateSize(self.env.model, _STATE))
        mujoco.mj_getState(self.env.model, self.env.data, state, _STATE)
        return state

    def start_episode(self, condition: int):
        """Put the env at the condition's initial state, as its ``reset`` left it; returns the env."""
        condition_index(condition, self.n_conditions)
        mujoco.mj_setState(self.env.model, self.env.data, self._starts[condition], _STATE)
        mujoco.mj_forward(self.env.model, self.env.data)
        return self.env

    def observe(self, env, x: np.ndarray) -> None:
        """Write the state of the (unwrapped) env ``env`` into x (dX,)."""
        data, layout = env.data, self.layout
        x[layout["joint_pos"]] = data.qpos[self.actuated_qpos]
        x[layout["joint_vel"]] = data.qvel[self.actuated_dofs]
        x[layout["other_pos"]] = data.qpos[self.other_qpos]
        x[layout["other_vel"]] = data.qvel[self.other_dofs]
        for name, a, b in self._bodies:
            x[layout[name]] = data.xpos[a] - data.xpos[b]

    def qpos_qvel(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The MuJoCo qpos (nq,) and qvel (nv,) a state x (dX,) holds."""
        qpos, qvel = np.empty(self.env.model.nq), np.empty(self.env.model.nv)
        qpos[self.actuated_qpos], qpos[self.other_qpos] = x[self.layout["joint_pos"]], x[self.layout["other_pos"]]
        qvel[self.actuated_dofs], qvel[self.other_dofs] = x[self.layout["joint_vel"]], x[self.layout["other_vel"]]
        return qpos, qvel

    def action_gains(self, condition: int) -> np.ndarray:
        """Joint acceleration per unit action at the condition's start, (dU,): the change of the driven
        joint's qacc when action i goes from 0 to its upper bound (MuJoCo's forward dynamics)."""
        model = self.env.model
        data = mujoco.MjData(model)
        mujoco.mj_setState(model, data, self._starts[condition], _STATE)
        gains = np.empty(self.dU)
        data.ctrl[:] = 0.0
        mujoco.mj_forward(model, data)
        rest = data.qacc[self.actuated_dofs].copy()
        for i in range(self.dU):  # dU forward passes of a small model
            data.ctrl[:] = 0.0
            data.ctrl[i] = self.action_high[i]
            mujoco.mj_forward(model, data)
            gains[i] = (data.qacc[self.actuated_dofs[i]] - rest[i]) / self.action_high[i]
        return gains

    def apply_action(self, env, u: np.ndarray, out: np.ndarray, condition: int, n: int, t: int) -> None:
        """One call of the env's own ``step`` with u (dU,) clipped to the action space into ``out``.

        Raises:
            SimulationError: a non-finite action, or a non-finite state after the step.
        """
        np.clip(u, self.action_low, self.action_high, out=out)
        where = f"condition {condition}, sample {n}, step {t}"
        if not np.isfinite(out).all():
            raise SimulationError(f"{where}: the policy returned a non-finite action {u}")
        env.step(out.copy())  # the env may keep the array it is given
        if not (np.isfinite(env.data.qpos).all() and np.isfinite(env.data.qvel).all()):
            raise SimulationError(f"{where}: simulation blew up (non-finite state)")

    def env_episode(self, policy: Policy, condition: int) -> tuple[float, float, int]:
        """Run ``policy`` without noise through the env's registered episode from ``condition``: a
        fresh ``gymnasium.make`` (its time limit), reset with the condition's seed (and qpos offset),
        stepped until it terminates or truncates; the policy is asked for step min(t, T − 1).

        Returns:
            the env's return (the sum of its rewards), the reward of its last step, the steps.
        """
        condition_index(condition, self.n_conditions)
        env = _make(self.config.env_id)
        reset(env.unwrapped, self.config.seeds[condition],
              self.config.qpos_offsets[condition] if self.config.qpos_offsets else None, wrapped=env)
        try:
            x, u, zero = np.empty(self.dX), np.empty(self.dU), np.zeros(self.dU)
            total, reward, t, done = 0.0, 0.0, 0, False
            while not done:
                self.observe(env.unwrapped, x)
                np.clip(policy.act(min(t, self.T - 1), x, zero), self.action_low, self.action_high, out=u)
                _, reward, terminated, truncated, _ = env.step(u.copy())
                total, t, done = total + float(reward), t + 1, terminated or truncated
        finally:
            env.close()
        return total, float(reward), t


def reset(env, seed: int, qpos_offset: tuple[float, ...] | None, wrapped=None) -> None:
    """``reset(seed=seed)`` (through ``wrapped`` when given, so its wrappers reset too), then add
    ``qpos_offset`` to qpos through the env's own ``set_state``."""
    (wrapped if wrapped is not None else env).reset(seed=seed)
    if qpos_offset is not None and any(qpos_offset):
        env.set_state(env.data.qpos + np.asarray(qpos_offset, dtype=np.float64), env.data.qvel.copy())


@dataclass(frozen=True)
class GymTaskConfig(SeededTaskConfig):
    """A gymnasium MuJoCo env for GPS: its conditions, a smooth cost and a success test.

    Args:
        agent: the env, its training seeds, the training horizon and the state's points.
        test_seeds: held-out seeds for ``gps eval --conditions test``.
        samples_per_condition: rollouts per condition per iteration.
        action_weight: w of the action cost 0.5 w Σ_i (u_i / bound_i)² per step.
        state_costs: the state terms of the cost (``gps.costs.StateCost``), summed.
        bounds_costs: soft bounds on state slices (``gps.costs.StateBoundsCost``).
        success_point: the point entry whose norm at the last step is the task's distance (Pusher:
            ``object_to_goal``), metres.
        success_radius: a sample succeeds when that distance is at most this, metres.
    """

    agent: GymAgentConfig
    success_point: str = "object_to_goal"
    success_radius: float = 0.05

    def __post_init__(self) -> None:
        super().__post_init__()
        positive("GymTaskConfig.success_radius", self.success_radius)
        require(self.success_point in [name for name, _, _ in self.agent.points],
                f"GymTaskConfig.success_point {self.success_point!r} is not one of agent.points")

    def build(self, conditions: str = "train", episodes: int = 1, seed: int = 0,
              initial_joint_noise: float = 0.0) -> "GymTask":
        """The task on its training seeds, its held-out ``"test"`` seeds or ``"all"``; each repeated
        ``episodes`` times (condition index = base · episodes + e), repeat e > 0 starting with the
        actuated joints perturbed by N(0, initial_joint_noise²) rad, drawn from ``seed``."""
        seeds = chosen_seeds(self.agent.seeds, self.test_seeds, conditions, episodes, initial_joint_noise)
        if episodes == 1 and seeds == self.agent.seeds:
            return GymTask(self)
        model = _make(self.agent.env_id).unwrapped.model
        seeds, offsets = repeated_starts(seeds, episodes, seed, initial_joint_noise, model.nq,
                                         model.jnt_qposadr[model.actuator_trnid[:, 0]])
        agent = dataclasses.replace(self.agent, seeds=seeds, qpos_offsets=offsets)
        return GymTask(dataclasses.replace(self, agent=agent))


class GymTask(SeededTask):
    """The task protocol (``gps.task.Task``) for a gymnasium MuJoCo env; it scores the env's own
    episodes (``gps.task.ScoresEpisodes``)."""

    def __init__(self, config: GymTaskConfig) -> None:
        super().__init__(config, GymAgent(config.agent))
        self.success_parameters = {"success_radius": config.success_radius}
        self._other_points = [name for name, _, _ in config.agent.points if name != config.success_point]
        self.metric_specs = (Metric("final_distance", f"final {config.success_point.replace('_', ' ')} distance", "m",
                                    "dist", threshold=config.success_radius, log_scale=True),) + tuple(
            Metric(f"final_{name}", f"final {name.replace('_', ' ')} distance", "m", name.split("_")[0],
                   log_scale=True) for name in self._other_points)
        self.episode_metric_specs = (Metric("env_return", f"{config.agent.env_id} return", "", "return"),
                                     Metric("env_final_reward", "env reward at the episode's last step", "",
                                            "last reward"))

    def final_distances(self, samples: SampleBatch) -> np.ndarray:
        """The norm of ``success_point`` at the last step, metres, (N,)."""
        return np.linalg.norm(samples.state(self.config.success_point)[:, -1], axis=-1)

    def metrics(self, samples: SampleBatch) -> dict[str, np.ndarray]:
        """``final_distance``: the success point's norm at the last step, and ``final_<point>`` the
        other points' (Pusher: ``final_tip_to_object``), metres, (N,)."""
        return {"final_distance": self.final_distances(samples),
                **{f"final_{name}": np.linalg.norm(samples.state(name)[:, -1], axis=-1) for name in self._other_points}}

    def success(self, samples: SampleBatch) -> np.ndarray:
        """The success point ends within ``success_radius``, bool (N,)."""
        return self.final_distances(samples) <= self.config.success_radius

    def check_video(self, camera: str | None, height: int = 240, width: int = 320) -> None:
        """ValueError unless ``camera`` (None: the env's own default view) is one of the model's cameras
        and the size fits its offscreen buffer."""
        model = self.agent.env.model
        names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam)]
        if camera is not None and camera not in names:
            raise ValueError(f"camera {camera!r} is not in the {self.config.agent.env_id} model; its cameras are "
                             f"{names} (or none: the env's default view)")
        buffer = (model.vis.global_.offwidth, model.vis.global_.offheight)
        if width > buffer[0] or height > buffer[1]:
            raise ValueError(f"a {width}x{height} video exceeds the model's offscreen buffer of "
                             f"{buffer[0]}x{buffer[1]} pixels")

    def write_video(self, batches: list[SampleBatch], conditions: list[int], path, camera: str | None = None,
                    height: int = 240, width: int = 320, captions: list | None = None, layout: str = "sequence"):
        """Replay every rollout's qpos and qvel in a rendering copy of the env (its own ``render``, its
        default view unless ``camera`` names one) and write the clips (:func:`agents.video.write_clips`).
        The scene's objects sit where each condition's reset put them: they are part of qpos."""
        import gymnasium

        from agents.rendering import select_gl_backend
        from agents.video import Caption, write_clips

        self.check_video(camera, height, width)
        select_gl_backend()
        env = gymnasium.make(self.config.agent.env_id, render_mode="rgb_array", width=width, height=height,
                             camera_name=camera)
        env.reset(seed=0)
        clips = []
        try:
            for batch in batches:
                for n in range(batch.N):
                    frames = np.empty((batch.T, height, width, 3), dtype=np.uint8)
                    for t, x in enumerate(batch.X[n]):
                        env.unwrapped.set_state(*self.agent.qpos_qvel(x))
                        frames[t] = env.render()
                    clips.append(frames)
        finally:
            env.close()
        captions = None if captions is None else [Caption(*c) for c in captions]
        return write_clips(clips, path, 1.0 / self.agent.dt, captions=captions, layout=layout)

    def score_episode(self, policy: Policy, condition: int) -> dict[str, float]:
        """The env's own episode from ``condition`` (see :meth:`GymAgent.env_episode`): ``env_return``
        (the sum of its rewards) and ``env_final_reward``."""
        total, last, _ = self.agent.env_episode(policy, condition)
        return {"env_return": total, "env_final_reward": last}
