"""The protocols between the algorithms and whatever simulates the robot and defines the task.

``gps`` knows a task only through these protocols: an agent that rolls out policies, a cost, a
named state layout, a success test and a set of named per-sample figures (:class:`Metric`). What
a task may do besides — render camera images, write a video, plot paths of a tracked point — it
declares explicitly (``Task.image_shape``, and the capability protocols :class:`RendersVideo`,
:class:`PlotsPaths`, :class:`TimesRendering`, :class:`DrawsScenes`, :class:`LinearisesDynamics`,
:class:`ScoresEpisodes` checked with ``isinstance``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Protocol, Sequence, runtime_checkable

import numpy as np

from gps.checks import not_empty, require
from gps.config import Config
from gps.costs.base import Cost
from gps.policy import Policy
from gps.samples import SampleBatch, StateLayout

#: The condition sets a task config builds: its training conditions, its held-out ones, or both.
CONDITION_SETS = ("train", "test", "all")


@dataclass(frozen=True)
class Metric(Config):
    """A per-sample figure a task reports: a ``metrics.jsonl`` key, a table column, a plot.

    Args:
        name: its key in ``metrics.jsonl`` and ``eval.json`` (an identifier).
        label: words for a plot axis.
        unit: its unit, e.g. ``"m"``.
        column: a short table header.
        threshold: the value the task's success test compares it with, drawn on its plot; None if none.
        log_scale: plot it on a logarithmic axis (for positive figures spanning decades).
    """

    name: str
    label: str
    unit: str
    column: str
    threshold: float | None = None
    log_scale: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        for field_name in ("name", "label", "column"):
            not_empty(f"Metric.{field_name}", getattr(self, field_name))
        require(self.name.isidentifier(), f"Metric.name must be an identifier (a metrics key), got {self.name!r}")


class Agent(Protocol):
    """Rolls out policies on a robot: MuJoCo here, a fake linear system in tests, a real arm later.

    Sampling goes through ``sample`` alone so that a pool of workers can serve it.
    """

    layout: StateLayout
    dU: int
    T: int
    dt: float  # control period, seconds
    n_conditions: int

    def sample(self, policy: Policy, condition: int, noise: np.ndarray) -> SampleBatch:
        """Roll out ``policy`` N times from ``condition``; ``noise`` is (N, T, dU) standard normal."""
        ...


class Task(Protocol):
    """An agent with its conditions, cost, success test and figures, as the runner and algorithms see it.

    Attributes:
        agent: rolls out the task's conditions (``agent.n_conditions`` of them, in the order the
            task config's ``build`` chose: training, held-out or both).
        cost: the cost of a sample batch, with its quadratic expansion.
        layout: names the slices of the state x (the agent's layout).
        samples_per_condition: rollouts per condition per iteration.
        noise_smoothing: σ of the temporal noise filter, in control steps.
        metric_specs: the figures ``metrics`` returns, in order.
        success_parameters: JSON-ready parameters of the success test (reach: the success
            distance), recorded with an evaluation.
        image_shape: (C, H, W) of the camera images the agent passes to a policy, or None when it
            renders none.
    """

    agent: Agent
    cost: Cost
    layout: StateLayout
    samples_per_condition: int
    noise_smoothing: float
    metric_specs: tuple[Metric, ...]
    success_parameters: Mapping[str, float]
    image_shape: tuple[int, int, int] | None

    def initial_state(self, condition: int) -> np.ndarray:
        """The condition's initial state x_0, (dX,)."""
        ...

    def action_scale(self) -> np.ndarray:
        """A per-dimension action scale (dU,) such as torque limits, for initial controllers."""
        ...

    def action_gains(self, condition: int) -> np.ndarray:
        """Acceleration per unit action at the condition's start (dU,): the guessed
        double-integrator model of the initial LQR controller."""
        ...

    def success(self, samples: SampleBatch) -> np.ndarray:
        """Whether each sample achieved the task, bool (N,)."""
        ...

    def metrics(self, samples: SampleBatch) -> dict[str, np.ndarray]:
        """The task's figures of each sample, ``{metric.name: (N,)}`` for every entry of ``metric_specs``."""
        ...


class TaskConfig(Protocol):
    """A task's typed configuration (``hyperparams/<task>.py``'s ``task``): builds the task."""

    def build(self, conditions: str = "train", episodes: int = 1, seed: int = 0,
              initial_joint_noise: float = 0.0) -> Task:
        """The task on one of ``CONDITION_SETS``; each condition repeated ``episodes`` times, repeats
        after the first starting at joint angles perturbed by N(0, initial_joint_noise²), drawn from ``seed``."""
        ...


@runtime_checkable
class RendersVideo(Protocol):
    """A task that can render rollouts offscreen and write them as a video."""

    def write_video(self, batches: list[SampleBatch], conditions: list[int], path: Path,
                    camera: str | None = None, height: int = 240, width: int = 320,
                    captions: list[tuple[str, str, bool]] | None = None, layout: str = "sequence") -> Path:
        """Write every rollout of ``batches`` (sampled from ``conditions``) to ``path`` (``.mp4`` or
        ``.gif``), one after another or, with ``layout="grid"``, side by side, at ``width`` × ``height``
        pixels; ``captions`` (title, outcome, success), one per rollout, are drawn on its frames, and
        each rollout's last frame is also written as a PNG beside the video. ValueError for an unknown
        camera, a bad size or a bad path."""
        ...

    def check_video(self, camera: str | None, height: int = 240, width: int = 320) -> None:
        """ValueError naming ``camera`` (None: the default) and the scene's cameras if it is not one
        of them, or the size if the renderer cannot draw it: checked before any rollout, so a typo
        costs no evaluation."""
        ...


@runtime_checkable
class PlotsPaths(Protocol):
    """A task with a point worth plotting along its rollouts (the arm's tool centre, a point mass).

    Attributes:
        path_label: what the point is, for the plot's title, e.g. ``"end-effector"``.
        path_views: the plot's panels, each (horizontal, vertical) axes from ``gps.plots.PATH_AXES``:
            the views in which the point moves (``gps.plots.DEFAULT_PATH_VIEWS``, top and side, for a
            point moving in 3D; a point on a table is better seen from above and against time).
    """

    path_label: str
    path_views: tuple[tuple[str, str], ...]

    def plotted_paths(self, samples: SampleBatch, condition: int) -> np.ndarray:
        """World positions of the point along each rollout, (N, T, 3), metres."""
        ...

    def plotted_goal(self, condition: int) -> np.ndarray:
        """Where the point should end up in the condition, (3,), metres."""
        ...


@runtime_checkable
class DrawsScenes(Protocol):
    """A task with a camera that can draw scenes beyond its conditions: its objects placed at random
    where its conditions could put them, the robot near where its rollouts go. Images and states
    only, no rollouts: what a vision policy's state estimate is fitted to (``predicted_state``)."""

    def random_scenes(self, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
        """``n`` scenes drawn from ``seed``: their full states (n, dX) and camera images (n, C, H, W) uint8."""
        ...


@runtime_checkable
class LinearisesDynamics(Protocol):
    """An agent that knows its own dynamics well enough to linearise them: a simulator, or a model of
    the robot. What the physics dynamics prior (``algorithm.local.dynamics.prior = "physics"`` or
    ``"gmm+physics"``) is built from."""

    def linearise_dynamics(self, X: np.ndarray, U: np.ndarray, condition: int) -> tuple[np.ndarray, np.ndarray]:
        """The control step x_{t+1} ≈ F_t [x_t; u_t] + f_t linearised around each (X[t], U[t]) of the
        condition, in the task's state space (the map the samples' transitions follow).

        Args:
            X: expansion states, (T, dX) (the iteration's mean trajectory).
            U: expansion actions, (T, dU).
            condition: index of the condition (its fixed scene: targets, objects).

        Returns:
            F (T, dX, dX + dU) and f (T, dX); entry T-1 is not used (zero).
        """
        ...


@runtime_checkable
class ScoresEpisodes(Protocol):
    """A task with an episode of its own beyond the training horizon — a benchmark's episode, whose
    score (such as a suite's return) ``gps eval`` reports beside the task's metrics.

    Attributes:
        episode_metric_specs: the figures ``score_episode`` returns, in order.
    """

    episode_metric_specs: tuple[Metric, ...]

    def score_episode(self, policy: Policy, condition: int) -> dict[str, float]:
        """Run ``policy`` without exploration noise through the task's own full episode from
        ``condition``; its figures ``{metric.name: value}`` for every entry of ``episode_metric_specs``."""
        ...


@runtime_checkable
class TimesRendering(Protocol):
    """An agent that counts the seconds it spends rendering camera images during rollouts."""

    rendering_seconds: float


def task_figures(task: Task, samples: SampleBatch) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The task's metrics ``{name: float (N,)}`` and success bool (N,) of a batch, checked.

    Raises:
        ValueError: the task returned other metrics than it declares, or arrays of the wrong shape.
    """
    figures = task.metrics(samples)
    names = [metric.name for metric in task.metric_specs]
    if list(figures) != names:
        raise ValueError(f"the task's metrics returned {list(figures)}, but it declares {names}")
    checked = {}
    for name, values in figures.items():
        values = np.asarray(values, dtype=np.float64)
        if values.shape != (samples.N,):
            raise ValueError(f"the task's metric {name!r} has shape {values.shape}, expected ({samples.N},)")
        checked[name] = values
    success = np.asarray(task.success(samples))
    if success.shape != (samples.N,) or success.dtype != np.bool_:
        raise ValueError(f"the task's success must be bool ({samples.N},), got {success.dtype} {success.shape}")
    return checked, success


def condition_means(task: Task, batches: Sequence[SampleBatch], prefix: str = "") -> dict[str, list[float]]:
    """Per condition, the mean of each metric and the success rate, keyed ``prefix + name``.

    Returns:
        ``{prefix + metric.name: [mean over the batch's samples, per batch], ...,
        prefix + "success_rate": [fraction of the batch's samples that succeed, per batch]}``.
    """
    figures = [task_figures(task, batch) for batch in batches]
    record = {f"{prefix}{metric.name}": [float(metrics[metric.name].mean()) for metrics, _ in figures]
              for metric in task.metric_specs}
    record[f"{prefix}success_rate"] = [float(success.mean()) for _, success in figures]
    return record
