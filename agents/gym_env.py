"""Gymnasium environments of the MuJoCo tasks, built from their hyperparameter files.

``import agents.gym_env`` registers one environment per task (:data:`ENVIRONMENTS`), so that
``gymnasium.make("gps/PandaReach-v0")`` gives the task of ``hyperparams/arm_reach.py`` exactly as
GPS sees it: the same agent (physics, control period, torque limits, state), the same cost object
and the same success test.

* Observation: the state the task's global policy sees, float32 — the whole state x, or the slices
  the hyperparameter file's policy config names (``observed_state``); for a task with a camera a
  ``Dict`` of ``image`` (uint8 (3, H, W), the image the policy sees) and ``state`` (the camera state).
* Action: a ∈ [−1, 1]^dU, the torque u = a · torque limits (N·m); a outside the box is clipped.
* Reward at step t: −l_t(x_t, u_t), the task's cost at that step — ``task.cost``'s value
  (:func:`gps.costs.cost_value`, without the derivatives GPS's C-step needs) on the episode so
  far, so its final-step terms land on the last step and the rewards of an episode sum to minus
  the cost GPS assigns the same rollout.
* Episodes: exactly T steps (``truncated`` at T, never ``terminated``); the last step's ``info``
  holds ``is_success`` (the task's success test) and the task's metrics. The observation a step
  returns is the state after its action; x_0…x_{T−1}, the states the actions were chosen at, are
  the rollout's states in GPS.
* Conditions: each reset draws one of the task's conditions uniformly with the reset's seed
  (``options={"condition": i}`` picks one): its training conditions, or with ``conditions="test"``
  (``gymnasium.make(id, conditions="test")``) its held-out ones, ``"all"`` both.

A simulator blow-up raises :class:`agents.errors.SimulationError`, as in GPS's rollouts.
"""

from __future__ import annotations

import importlib
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from agents.camera import DEFAULT_CAMERA
from agents.rollout import MujocoAgent
from gps.algorithms.global_policy import observed_indices
from gps.costs import cost_value
from gps.samples import SampleBatch

#: Registered environment ids and the hyperparameter file (``hyperparams/<name>.py``) each is built from.
ENVIRONMENTS = {
    "gps/PandaReach-v0": "arm_reach",
    "gps/PegInsert-v0": "peg_insert",
    "gps/PandaReachVision-v0": "arm_reach_vision",
    "gps/PegInsertVision-v0": "peg_insert_vision",
    "gps/PushBlock-v0": "push_block",
}
#: Each environment's episode length T (its ``spec.max_episode_steps``), stated here because reading it
#: from the hyperparameter files would import all of them with this module; a test checks them.
EPISODE_STEPS = {env_id: 100 for env_id in ENVIRONMENTS}


def task_observation(hyperparams: Any, algorithm: str | None) -> tuple[str, ...] | None:
    """The state slices the global policy of ``hyperparams.algorithms[algorithm]`` observes (None: all).

    Args:
        hyperparams: a hyperparameter module (``task`` and ``algorithms``).
        algorithm: a key of ``algorithms``; None: the first algorithm with a global policy, or the
            whole state when none has one (a ``traj_opt``-only file).
    """
    algorithms = hyperparams.algorithms
    if algorithm is not None:
        if algorithm not in algorithms:
            raise ValueError(f"algorithm {algorithm!r} is not in the hyperparameter file's algorithms {list(algorithms)}")
        policy = getattr(algorithms[algorithm], "policy", None)
        return None if policy is None else policy.observed_state
    for config in algorithms.values():
        policy = getattr(config, "policy", None)
        if policy is not None:
            return policy.observed_state
    return None


class GPSTaskEnv(gymnasium.Env):
    """One GPS task as a gymnasium environment (see the module docstring).

    Args:
        hyperparams: the hyperparameter file's name (``hyperparams/<name>.py``).
        task_config: a task config to use instead of the file's ``task`` (e.g. changed with
            ``dataclasses.replace``); the file still supplies the observed state.
        algorithm: whose policy config names the observed state (see :func:`task_observation`).
        conditions: which of the task's conditions episodes start from: ``"train"``, ``"test"`` (held
            out) or ``"all"``.
        render_mode: None or ``"rgb_array"``.
        width, height: size of ``render()``'s frames, pixels.
        camera: the camera ``render()`` draws from.

    Attributes:
        task: the GPS task (``task.agent`` the simulator, ``task.cost`` the cost).
        torque_limits: torque of a = ±1 per joint, N·m, (dU,).
        condition: the condition of the current episode.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(self, hyperparams: str = "arm_reach", task_config: Any = None, algorithm: str | None = None,
                 conditions: str = "train", render_mode: str | None = None, width: int = 320, height: int = 240,
                 camera: str = DEFAULT_CAMERA) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        if conditions not in ("train", "test", "all"):
            raise ValueError(f"conditions must be 'train', 'test' or 'all', got {conditions!r}")
        module = importlib.import_module(f"hyperparams.{hyperparams}")
        self.task = (module.task if task_config is None else task_config).build(conditions=conditions)
        agent = self.task.agent
        if not isinstance(agent, MujocoAgent):
            raise ValueError(f"hyperparams/{hyperparams}.py's task is not a MuJoCo task "
                             f"(its agent is a {type(agent).__name__})")
        self.agent: MujocoAgent = agent
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / agent.dt))}
        self._frame = (int(height), int(width), str(camera))
        self.torque_limits = np.array(agent.action_limits)
        self._observed = observed_indices(agent.layout, task_observation(module, algorithm))
        self._camera = agent.rollout.camera
        self.action_space = spaces.Box(-1.0, 1.0, shape=(agent.dU,), dtype=np.float32)
        state_space = spaces.Box(-np.inf, np.inf, shape=(self._observed.size,), dtype=np.float32)
        if self._camera is None:
            self.observation_space = state_space
        else:
            self.observation_space = spaces.Dict({
                "image": spaces.Box(0, 255, shape=self._camera.image_shape, dtype=np.uint8), "state": state_space})
        T, dX, dU = agent.T, agent.dX, agent.dU
        # The episode so far, as a one-sample batch: the cost and success test read it.
        self._X = np.zeros((1, T, dX))
        self._U = np.zeros((1, T, dU))
        self._jacobians = np.zeros((1, T, agent.jacobian_rows, agent.physics.model.ptr.nv))
        self._images = None if self._camera is None else np.zeros((1, T, *self._camera.image_shape), dtype=np.uint8)
        self._x = np.zeros(dX)  # the current state (after the last action)
        self._jacobian = np.zeros(self._jacobians.shape[2:])
        self._image = None if self._camera is None else np.zeros(self._camera.image_shape, dtype=np.uint8)
        self._t = 0
        self.condition = 0

    @property
    def episode(self) -> SampleBatch:
        """The current episode's steps so far as GPS records a rollout: X (1, t, dX), U (1, t, dU)."""
        t = self._t
        return SampleBatch(X=self._X[:, :t], U=self._U[:, :t], noise=np.zeros_like(self._U[:, :t]),
                           layout=self.agent.layout,
                           ee_jacobians=self._jacobians[:, :t] if self.agent.jacobian_rows else None,
                           images=None if self._images is None else self._images[:, :t])

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode at one of the conditions: ``options["condition"]``, else one drawn uniformly.

        Returns:
            (observation of x_0, ``{"condition": index}``).
        """
        super().reset(seed=seed)
        condition = None if options is None else options.get("condition")
        if condition is None:
            condition = int(self.np_random.integers(self.agent.n_conditions))
        elif isinstance(condition, bool) or not isinstance(condition, (int, np.integer)) \
                or not 0 <= condition < self.agent.n_conditions:
            raise ValueError(f"options['condition'] must be an int in [0, {self.agent.n_conditions}), got {condition!r}")
        self.condition = int(condition)
        self.agent.start_episode(self.condition)
        self._t = 0
        self._X[:] = 0.0
        self._U[:] = 0.0
        self._jacobians[:] = 0.0
        self._observe()
        return self._observation(), {"condition": self.condition}

    def step(self, action):
        """Apply u = clip(action, −1, 1) · torque limits for one control period.

        Returns:
            (observation of the state after the action, −l_t, False, t + 1 == T, info); the last
            step's info holds ``is_success`` and the task's metrics (floats).
        Raises:
            SimulationError: NaN or runaway accelerations.
        """
        t = self._t
        if t >= self.agent.T:
            raise RuntimeError(f"the episode has ended after {self.agent.T} steps; call reset()")
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (self.agent.dU,):
            raise ValueError(f"action must be ({self.agent.dU},), got {action.shape}")
        self._X[0, t] = self._x
        self._jacobians[0, t] = self._jacobian
        if self._images is not None:
            self._images[0, t] = self._image
        u = np.clip(action, -1.0, 1.0) * self.torque_limits
        self.agent.apply_action(u, self._U[0, t], self.condition, 0, t)
        self._t = t + 1
        self._observe()
        # The cost of step t depends on x_t, u_t and t; the batch's later steps are zeros.
        t_steps = self.agent.T
        batch = SampleBatch(X=self._X, U=self._U, noise=np.zeros_like(self._U), layout=self.agent.layout,
                            ee_jacobians=self._jacobians if self.agent.jacobian_rows else None)
        cost = float(cost_value(self.task.cost, batch)[0, t])  # the value alone: no derivatives
        truncated = self._t == t_steps
        info: dict[str, Any] = {}
        if truncated:
            episode = self.episode
            info["is_success"] = bool(self.task.success(episode)[0])
            info.update({name: float(values[0]) for name, values in self.task.metrics(episode).items()})
        return self._observation(), -cost, False, truncated, info

    def render(self) -> np.ndarray | None:
        """The current state from ``camera``, uint8 (height, width, 3); None without a render mode."""
        if self.render_mode is None:
            return None
        height, width, camera = self._frame
        return self.agent.render_frames(self._x[None], self.condition, height=height, width=width, camera=camera)[0]

    def _observe(self) -> None:
        """Read the simulator's current state (and image) into ``_x`` (``_jacobian``, ``_image``)."""
        self.agent.observe(self._x, self._jacobian)
        if self._image is not None:  # the kinematics are current after observe, as in a rollout
            self.agent.camera_renderer.render(self.agent.physics.data.ptr, out=self._image)

    def _observation(self):
        state = self._x[self._observed].astype(np.float32)
        if self._image is None:
            return state
        return {"image": self._image.copy(), "state": state}


def register_environments() -> None:
    """Register every entry of :data:`ENVIRONMENTS` with gymnasium (again: a no-op)."""
    for env_id, hyperparams in ENVIRONMENTS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=GPSTaskEnv, kwargs={"hyperparams": hyperparams},
                               max_episode_steps=EPISODE_STEPS[env_id])


register_environments()
