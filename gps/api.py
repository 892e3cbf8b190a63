"""The Python door into a trained run, as the command line uses it::

    import gps
    run = gps.load_run(RUN_DIR)          # its latest completed iteration, or iteration=N
    policy = run.policy()                # the global policy, or a traj_opt run's local controllers
    action = policy.predict(obs)         # a gym observation in, a gym action in [-1, 1] out
    torques = policy.torques(obs)        # the same in N·m

``run.metrics`` are the records of ``metrics.jsonl``, ``run.config`` the resolved configuration,
``run.evaluate(...)`` is ``gps eval``, ``run.export(...)`` is ``gps export`` (both commands go through
this door) and ``run.env()`` the run's task as a gymnasium environment
(:class:`agents.gym_env.GPSTaskEnv`), whose observations ``predict`` takes.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from gps.errors import UserError
from gps.experiment import ExperimentConfig
from gps.io import read_jsonl


@dataclass(frozen=True)
class TrainedRun:
    """A run folder at one of its checkpointed iterations (build with :func:`load_run`).

    Args:
        folder: the run folder.
        config: its resolved configuration (``config.json``).
        iteration: the iteration whose checkpoint is used.
        metrics: every record of ``metrics.jsonl``, one per completed iteration.
    """

    folder: Path
    config: ExperimentConfig
    iteration: int
    metrics: tuple[dict, ...]

    def policy(self) -> "GymPolicy | LocalControllerPolicy":
        """The run's global policy; for an algorithm without one (``traj_opt``), its local controllers."""
        from gps.evaluation import load_trained_policy, local_controllers, trains_global_policy

        task = self._task()
        limits = getattr(task.agent, "action_limits", None)
        if trains_global_policy(self.config):
            return GymPolicy(load_trained_policy(self.folder, self.config, self.iteration, task), limits)
        return LocalControllerPolicy(local_controllers(self.folder, self.config, self.iteration), limits)

    def evaluate(self, conditions: str | None = None, episodes: int = 1, seed: int = 0,
                 initial_joint_noise: float = 0.02, out: Path | None = None, video: Path | None = None,
                 camera: str | None = None, video_size: tuple[int, int] = (320, 240),
                 video_layout: str = "sequence") -> dict:
        """``gps eval`` at this iteration: noiseless rollouts, the record it writes (to ``out``, default
        ``RUN_DIR/eval.json``), and with ``video`` their clip; the arguments are
        :func:`gps.evaluation.evaluate_checkpoint`'s."""
        from gps.evaluation import evaluate_checkpoint

        return evaluate_checkpoint(self.folder, self.config, self.iteration, conditions=conditions,
                                   episodes=episodes, seed=seed, initial_joint_noise=initial_joint_noise, out=out,
                                   video=None if video is None else Path(video), camera=camera,
                                   video_size=video_size, video_layout=video_layout)

    def export(self, out: Path | None = None, format: str = "torchscript") -> Path:
        """``gps export`` at this iteration: the global policy as a TorchScript, ONNX or torch.export
        file (default ``RUN_DIR/policy_torchscript.pt`` …) that needs no gps package; its path
        (:func:`gps.evaluation.export_checkpoint`)."""
        from gps.evaluation import export_checkpoint

        return export_checkpoint(self.folder, self.config, self.iteration, out=out, format=format)

    def env(self, **kwargs: Any):
        """The run's task as a gymnasium environment whose observations :meth:`GymPolicy.predict` takes
        (``kwargs`` go to :class:`agents.gym_env.GPSTaskEnv`: ``render_mode``, ``width`` …)."""
        from agents.gym_env import GPSTaskEnv

        return GPSTaskEnv(hyperparams=self.config.task_name, task_config=self.config.task,
                          algorithm=self.config.algorithm_name, **kwargs)

    def _task(self):
        try:
            return self.config.task.build()
        except (ValueError, TypeError) as error:
            raise UserError(f"cannot build the task: {error}") from None


def load_run(run_dir: str | Path, iteration: int | None = None) -> TrainedRun:
    """The run in ``run_dir`` at ``iteration`` (default: its latest completed one).

    Raises:
        UserError: not a run folder, no completed iteration, or no checkpoint of ``iteration`` (the
            run keeps the latest two).
    """
    from gps.evaluation import load_run as load_latest
    from gps.run_folder import METRICS_FILE, checkpoint_path

    folder = Path(run_dir)
    config, latest = load_latest(folder)
    if iteration is None:
        iteration = latest
    elif isinstance(iteration, bool) or not isinstance(iteration, (int, np.integer)):
        raise UserError(f"iteration must be an integer, got {iteration!r}")
    iteration = int(iteration)
    if not checkpoint_path(folder, iteration).is_dir():
        kept = sorted(p.name for p in (folder / "checkpoints").glob("iteration_*"))
        raise UserError(f"run {folder} has no checkpoint of iteration {iteration} (it keeps {', '.join(kept)})")
    return TrainedRun(folder=folder, config=config, iteration=iteration,
                      metrics=tuple(read_jsonl(folder / METRICS_FILE)))


class GymPolicy:
    """A global policy's mean action for gym observations.

    An observation is what :class:`agents.gym_env.GPSTaskEnv` returns: the observed state (dO,) or a
    batch (B, dO), or for a vision policy ``{"image": (3, H, W) uint8, "state": (dS,)}`` (batched:
    (B, 3, H, W) and (B, dS)).
    """

    def __init__(self, policy, torque_limits: np.ndarray | None) -> None:
        self.global_policy = policy
        self.torque_limits = None if torque_limits is None else np.asarray(torque_limits, dtype=np.float64)

    def torques(self, obs: Any) -> np.ndarray:
        """μ_θ(o), N·m: (dU,) for one observation, (B, dU) for a batch, float64."""
        from gps.policy_opt.policy import PolicyInputs

        images, state = self._split(obs)
        single = state.ndim == 1
        state = np.atleast_2d(state)
        if images is not None and single:
            images = images[None]
        mean = self.global_policy.mean_actions(PolicyInputs(obs=state.astype(np.float32), images=images))
        return mean[0] if single else mean

    def predict(self, obs: Any) -> np.ndarray:
        """The gym action of :meth:`torques`: u / torque limits, clipped to [−1, 1], float32."""
        if self.torque_limits is None:
            raise UserError("this task's agent has no torque limits, so no gym action: use torques()")
        return np.clip(self.torques(obs) / self.torque_limits, -1.0, 1.0).astype(np.float32)

    def _split(self, obs: Any) -> tuple[np.ndarray | None, np.ndarray]:
        if self.global_policy.uses_images:
            if not isinstance(obs, Mapping) or not {"image", "state"} <= set(obs):
                raise UserError("a vision policy takes {'image': uint8 (3, H, W), 'state': (dS,)} observations")
            return np.asarray(obs["image"], dtype=np.uint8), np.asarray(obs["state"], dtype=np.float64)
        if isinstance(obs, Mapping):
            raise UserError("a state policy takes the observed state as an array, not a mapping")
        return None, np.asarray(obs, dtype=np.float64)


class LocalControllerPolicy:
    """A ``traj_opt`` run's local controllers: each condition's time-varying linear feedback, so an
    action needs the condition and the time step besides the (whole) state."""

    def __init__(self, controllers, torque_limits: np.ndarray | None) -> None:
        self.controllers = tuple(controllers)
        self.torque_limits = None if torque_limits is None else np.asarray(torque_limits, dtype=np.float64)

    def torques(self, obs: Any, t: int, condition: int) -> np.ndarray:
        """The mean action K_t x + k_t of ``condition``'s controller at step ``t``, N·m, (dU,)."""
        if not 0 <= condition < len(self.controllers):
            raise UserError(f"condition {condition} is not one of the run's {len(self.controllers)} "
                            "training conditions")
        controller = self.controllers[condition]
        if not 0 <= t < controller.T:
            raise UserError(f"time step {t} is outside [0, {controller.T})")
        return controller.K[t] @ np.asarray(obs, dtype=np.float64) + controller.k[t]

    def predict(self, obs: Any, t: int, condition: int) -> np.ndarray:
        """The gym action of :meth:`torques`: u / torque limits, clipped to [−1, 1], float32."""
        if self.torque_limits is None:
            raise UserError("this task's agent has no torque limits, so no gym action: use torques()")
        return np.clip(self.torques(obs, t, condition) / self.torque_limits, -1.0, 1.0).astype(np.float32)
