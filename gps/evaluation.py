"""Evaluating and exporting a run: noiseless rollouts of its global policy (or, for an algorithm
without one, of its local controllers on their own training conditions), success rates, and exporting
its global policy (TorchScript, ONNX, torch.export).

What is here works on a run already loaded (its folder, config and checkpointed iteration); the door
into a run, for users and for ``gps eval`` and ``gps export`` alike, is :func:`gps.load_run` and its
:class:`gps.api.TrainedRun` (``run.evaluate``, ``run.export``)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from gps.algorithms import ALGORITHMS, algorithm_class, build_algorithm
from gps.algorithms.base import Algorithm
from gps.errors import RunError, UserError, describe_os_error
from gps.experiment import ExperimentConfig
from gps.io import atomic_write_json, check_can_create
from gps.policy_opt.export import DEFAULT_FILES, EXPORT_FORMATS, ExportError, export_policy
from gps.run_folder import checkpoint_path, read_run
from gps.task import Metric, RendersVideo, ScoresEpisodes, task_figures
from gps.threads import single_threaded

EVAL_FILE = "eval.json"


def load_run(run_dir: Path) -> tuple[ExperimentConfig, int]:
    """The run's config and its last completed iteration."""
    config, last = read_run(run_dir)
    if last is None:
        raise UserError(f"run {run_dir} has no completed iteration yet ('gps resume {run_dir}' trains it)")
    return config, last["iteration"]


def trains_global_policy(config: ExperimentConfig) -> bool:
    """Whether the run's algorithm trains a global policy besides its local controllers."""
    return algorithm_class(config.algorithm_name).trains_global_policy


def global_policy_algorithms() -> str:
    """The registered algorithms that train a global policy, for messages: ``mdgps, badmm or pilqr_mdgps``."""
    names = [name for name in ALGORITHMS if algorithm_class(name).trains_global_policy]
    return ", ".join(names[:-1]) + " or " + names[-1] if len(names) > 1 else names[0]


def policy_config(config: ExperimentConfig, action: str = "evaluate"):
    """The run's global-policy config; a run without one is a ``UserError`` saying what to ``action``."""
    if not trains_global_policy(config):
        raise UserError(f"run uses algorithm {config.algorithm_name!r}, which trains no global policy; "
                        f"{action} a run of {global_policy_algorithms()}")
    return config.algorithm.policy


def run_algorithm(config: ExperimentConfig, task: Any) -> Algorithm:
    """The run's algorithm, built for ``task`` (the run's, or its held-out conditions)."""
    try:
        return build_algorithm(config.algorithm_name, config.algorithm, task)
    except (ValueError, TypeError) as error:
        raise UserError(f"cannot build the task: {error}") from None


def local_controllers(run_dir: Path, config: ExperimentConfig, iteration: int) -> tuple:
    """The local controllers (one per training condition) saved at ``iteration``."""
    try:
        task = config.task.build()
    except (ValueError, TypeError) as error:
        raise UserError(f"cannot build the task: {error}") from None
    algorithm = run_algorithm(config, task)
    return algorithm.load_checkpoint(checkpoint_path(Path(run_dir), iteration)).local.controllers


def rollout_policies(run_dir: Path, config: ExperimentConfig, iteration: int, task: Any, conditions: str,
                     episodes: int) -> list:
    """The policy to roll out from each condition of ``task`` (built with ``episodes`` repeats).

    A global policy serves every condition; local controllers only their own training condition
    (condition c of the built task is training condition c // episodes).
    """
    if trains_global_policy(config):
        return [trained_policy(run_dir, config, iteration, task)] * task.agent.n_conditions
    if conditions != "train":
        raise UserError(f"run uses algorithm {config.algorithm_name!r}, which trains no global policy, only one "
                        f"controller per training condition: evaluate it with --conditions train, or train "
                        f"{global_policy_algorithms()} for --conditions {conditions}")
    controllers = local_controllers(run_dir, config, iteration)
    return [controllers[c // episodes] for c in range(task.agent.n_conditions)]


def trained_policy(run_dir: Path, config: ExperimentConfig, iteration: int, task: Any):
    """The global policy saved at ``iteration``, rebuilt for ``task`` (its shapes must match), as the
    agent rolls it out (``Algorithm.load_policy``; its network is ``.policy``)."""
    policy_config(config)
    path = checkpoint_path(Path(run_dir), iteration)
    if not path.is_dir():
        raise UserError(f"run {run_dir} has no checkpoint at iteration {iteration} ({path} is missing)")
    return run_algorithm(config, task).load_policy(path)


def load_trained_policy(run_dir: Path, config: ExperimentConfig, iteration: int, task: Any):
    """The network of :func:`trained_policy`."""
    return trained_policy(run_dir, config, iteration, task).policy


def _summary(specs: tuple[Metric, ...], metrics: dict[str, np.ndarray], success: np.ndarray, costs: np.ndarray) -> dict:
    """Episodes, success rate, mean and max of each metric, and mean cost of some episodes."""
    summary = {"episodes": int(success.size), "success_rate": float(success.mean())}
    for metric in specs:
        values = metrics[metric.name]
        summary[f"mean_{metric.name}"] = float(values.mean())
        summary[f"max_{metric.name}"] = float(values.max())
    summary["mean_cost"] = float(costs.mean())
    return summary


def evaluate_checkpoint(run_dir: Path, config: ExperimentConfig, iteration: int, conditions: str | None = None,
                        episodes: int = 1, seed: int = 0, initial_joint_noise: float = 0.02,
                        video: Path | None = None, camera: str | None = None, out: Path | None = None,
                        video_size: tuple[int, int] = (320, 240), video_layout: str = "sequence") -> dict:
    """Roll out the global policy of the run in ``run_dir`` (resolved configuration ``config``) saved
    at ``iteration`` without exploration noise and write ``out`` (default ``RUN_DIR/eval.json``):
    :meth:`gps.api.TrainedRun.evaluate`, ``gps eval``.

    A run of an algorithm without a global policy (``traj_opt``) is evaluated through its local
    controllers' means, each on its own training condition (``conditions="train"`` only).

    Args:
        conditions: ``train``, ``test`` (held-out targets) or ``all``; None: ``test`` for a run with a
            global policy, ``train`` for one without (its controllers serve only their own conditions).
        episodes: episodes per condition; the first starts exactly at the condition's initial
            state, the others at joint angles perturbed by N(0, initial_joint_noise²) rad, drawn from
            ``seed``.
        video: if given, an ``.mp4`` or ``.gif`` of every episode rendered offscreen.
        camera: the camera of the video (default: the task's).
        video_size: its (width, height), pixels; video_layout: ``sequence`` (one episode after
            another) or ``grid`` (side by side). Each episode is captioned (experiment, condition,
            training or held-out, step, and its outcome at the end), and its last frame also written
            as ``<video stem>_episodeNN.png``.
        out: the JSON file to write; default ``RUN_DIR/eval.json``, which each evaluation replaces.
    Returns:
        The evaluation record: what was rolled out (``evaluated``: ``global_policy`` or
        ``local_controllers``), per condition and overall the task's success rate, the mean and max
        of each of its metrics (``mean_<metric>``, ``max_<metric>``) and the mean cost; ``metrics``
        describes the metrics, and the task's success parameters are recorded alongside. A task that
        scores episodes of its own (:class:`gps.task.ScoresEpisodes`, a benchmark's full episode) adds
        those figures as metrics, from one such episode per rolled-out condition.
    """
    run_dir = Path(run_dir)
    if conditions is None:
        conditions = "test" if trains_global_policy(config) else "train"
    if not trains_global_policy(config) and conditions != "train":
        rollout_policies(run_dir, config, iteration, None, conditions, episodes)  # refuses, before any work
    if camera is not None and video is None:
        raise UserError("--camera names the camera of the video: give --video FILE too")
    if video is not None and video.suffix.lower() not in (".mp4", ".gif"):
        raise UserError(f"--video {video}: the file must end in .mp4 or .gif")
    out = run_dir / EVAL_FILE if out is None else Path(out)
    # Before the rollouts: a file that cannot be written is bad input, not a lost evaluation.
    check_can_create(out, "evaluation file")
    if video is not None:
        check_can_create(video, "--video")
    task = _evaluation_task(config, conditions, episodes, seed, initial_joint_noise, video, camera, video_size)
    policies = rollout_policies(run_dir, config, iteration, task, conditions, episodes)
    batches, figures = _noiseless_rollouts(task, policies)
    record = _evaluation_record(run_dir, config, iteration, conditions, episodes, seed, initial_joint_noise, task,
                                policies, batches, figures)
    if video is not None:
        record["video"] = _write_video(config, conditions, episodes, task, batches, figures, video, camera,
                                       video_size, video_layout)
    _write_evaluation(out, record)
    return record


def _evaluation_task(config: ExperimentConfig, conditions: str, episodes: int, seed: int,
                     initial_joint_noise: float, video: Path | None, camera: str | None,
                     video_size: tuple[int, int]) -> Any:
    """The run's task on the evaluated conditions (see :func:`evaluate_run`), checked able to render
    the video if one is asked for; a ``UserError`` for either, before any rollout."""
    try:
        task = config.task.build(conditions=conditions, episodes=episodes, seed=seed,
                                 initial_joint_noise=initial_joint_noise)
    except (ValueError, TypeError) as error:
        raise UserError(f"cannot build the task's {conditions} conditions: {error}") from None
    if video is not None:  # before the rollouts, as every other check of the input
        if not isinstance(task, RendersVideo):
            raise UserError(f"--video: task {config.task_name!r} cannot render videos")
        try:
            task.check_video(camera, height=video_size[1], width=video_size[0])
        except ValueError as error:
            raise UserError(f"--video: {error}") from None
    return task


def _noiseless_rollouts(task: Any, policies: list) -> tuple[list, list]:
    """One episode of each condition's policy without exploration noise, and the task's figures of
    each: (batches, [(metrics, success)]), one per condition of ``task``."""
    agent = task.agent
    batches = []
    with single_threaded():
        for condition, policy in enumerate(policies):
            batches.append(agent.sample(policy, condition, np.zeros((1, agent.T, agent.dU))))
    figures = [task_figures(task, batch) for batch in batches]
    return batches, figures


def _episode_figures(task: Any, policies: list, batches: list, figures: list,
                     episodes: int) -> tuple[tuple[Metric, ...], dict[str, np.ndarray], np.ndarray, np.ndarray]:
    """The metrics described, and per base condition and repeat (M, episodes) each metric, success and
    cost; a task that scores episodes of its own adds those, from one such episode per condition."""
    # Condition c of the built task is base condition c // episodes, repeat c % episodes.
    metrics = {metric.name: np.concatenate([f[metric.name] for f, _ in figures]).reshape(-1, episodes)
               for metric in task.metric_specs}
    success = np.concatenate([s for _, s in figures]).reshape(-1, episodes)
    costs = np.array([float(task.cost.evaluate(batch).l.sum()) for batch in batches]).reshape(-1, episodes)
    specs = tuple(task.metric_specs)
    if isinstance(task, ScoresEpisodes):  # the task's own full episodes (a benchmark's return), beside its metrics
        with single_threaded():
            scores = [task.score_episode(policy, condition) for condition, policy in enumerate(policies)]
        specs += tuple(task.episode_metric_specs)
        for metric in task.episode_metric_specs:
            metrics[metric.name] = np.array([float(score[metric.name]) for score in scores]).reshape(-1, episodes)
    return specs, metrics, success, costs


def _evaluation_record(run_dir: Path, config: ExperimentConfig, iteration: int, conditions: str, episodes: int,
                       seed: int, initial_joint_noise: float, task: Any, policies: list, batches: list,
                       figures: list) -> dict:
    """The evaluation record of :func:`evaluate_run` (without its video)."""
    specs, metrics, success, costs = _episode_figures(task, policies, batches, figures, episodes)
    return {
        "run": str(run_dir), "iteration": iteration,
        "evaluated": "global_policy" if trains_global_policy(config) else "local_controllers",
        "conditions": conditions, "episodes_per_condition": episodes,
        "seed": seed, "initial_joint_noise": initial_joint_noise, **task.success_parameters,
        "metrics": [dataclasses.asdict(metric) for metric in specs],
        "per_condition": [_summary(specs, {name: values[m] for name, values in metrics.items()}, success[m], costs[m])
                          for m in range(success.shape[0])],
        "overall": _summary(specs, {name: values.ravel() for name, values in metrics.items()}, success.ravel(),
                            costs.ravel()),
    }


def _write_video(config: ExperimentConfig, conditions: str, episodes: int, task: Any, batches: list, figures: list,
                 video: Path, camera: str | None, video_size: tuple[int, int], video_layout: str) -> str:
    """Render every episode of ``batches`` into ``video``, captioned; its path, as the record names it."""
    try:
        captions = _captions(config, conditions, episodes, task, figures)
        task.write_video(batches, list(range(task.agent.n_conditions)), Path(video), camera=camera,
                         width=video_size[0], height=video_size[1], captions=captions, layout=video_layout)
    except ValueError as error:
        raise UserError(f"--video: {error}") from None
    except OSError as error:
        raise UserError(f"--video: cannot write {describe_os_error(error)}") from None
    return str(video)


def _write_evaluation(out: Path, record: dict) -> None:
    """Write ``record`` to ``out`` (atomically); a ``UserError`` if it cannot be written."""
    try:
        atomic_write_json(out, record)
    except OSError as error:
        raise UserError(f"cannot write the evaluation: {describe_os_error(error)}") from None


def run_export_metadata(config: ExperimentConfig, task: Any) -> dict:
    """What an exported file needs beyond the network to be used on its own: the task and algorithm,
    the observation's named slices in input order (and the image's shape), and the action's units,
    torque limits and how the gymnasium environment's action relates to it."""
    layout = task.agent.layout
    names = config.algorithm.policy.observed_state or layout.names
    sizes = dict(layout.fields)
    slices, start = [], 0
    for name in names:
        slices.append({"name": name, "start": start, "size": int(sizes[name])})
        start += int(sizes[name])
    limits = getattr(task.agent, "action_limits", None)
    image = config.task.agent.camera if getattr(config.algorithm.policy.network, "kind", "") == "visuomotor" else None
    return {
        "task": config.task_name, "algorithm": config.algorithm_name,
        "observation": {"state": slices, "image": None if image is None else list(image.image_shape)},
        "action": {"units": "N·m", "meaning": "the mean joint torques of the global policy",
                   "torque_limits": None if limits is None else [float(v) for v in limits],
                   "gym_action": "torque / torque_limits, clipped to [-1, 1] (agents.gym_env)"},
    }


def _captions(config: ExperimentConfig, conditions: str, episodes: int, task: Any, figures: list) -> list:
    """(title, outcome, success) of each evaluated episode, for the video's overlay."""
    # Of "all", the training conditions come first.
    n_train = config.task.build(conditions="train").agent.n_conditions if conditions == "all" else 0
    metric = next((m for m in task.metric_specs if m.threshold is not None), task.metric_specs[0])
    captions = []
    for c, (values, success) in enumerate(figures):
        base, repeat = divmod(c, episodes)
        held_out = conditions == "test" or (conditions == "all" and base >= n_train)
        index = base - n_train if conditions == "all" and held_out else base
        title = f"{config.task_name}  condition {index} ({'held-out' if held_out else 'training'})"
        if episodes > 1:
            title += f"  episode {repeat + 1}/{episodes}"
        value = float(values[metric.name][0])
        shown = f"{100 * value:.1f} cm" if metric.unit == "m" else f"{value:.3g} {metric.unit}"
        captions.append((title, f"{'success' if success[0] else 'miss'}: {metric.label} {shown}", bool(success[0])))
    return captions


def export_checkpoint(run_dir: Path, config: ExperimentConfig, iteration: int, out: Path | None = None,
                      format: str = "torchscript") -> Path:
    """Write the global policy of the run in ``run_dir`` (resolved configuration ``config``) saved at
    ``iteration``, normalisation included, as a file that needs no gps package:
    :meth:`gps.api.TrainedRun.export`, ``gps export``.

    Args:
        format: one of ``gps.policy_opt.export.EXPORT_FORMATS``: TorchScript (torch alone), ONNX
            (checked in onnxruntime) or a ``torch.export`` program (``.pt2``).
        out: the file; default ``RUN_DIR/`` + the format's ``DEFAULT_FILES`` name.
    Raises:
        UserError: an unknown format, a run without a trained policy, an unwritable path, or the
            format's packages missing.
        RunError: the exported file does not reproduce the policy (nothing is written).
    """
    if format not in EXPORT_FORMATS:
        raise UserError(f"export format must be one of {', '.join(EXPORT_FORMATS)}; got {format!r}")
    run_dir = Path(run_dir)
    policy_config(config, action="export")
    path = Path(out) if out is not None else run_dir / DEFAULT_FILES[format]
    check_can_create(path, "export file")
    try:
        task = config.task.build()
    except (ValueError, TypeError) as error:
        raise UserError(f"cannot build the task: {error}") from None
    policy = load_trained_policy(run_dir, config, iteration, task)
    try:
        export_policy(policy, path, format, metadata=run_export_metadata(config, task))
    except ImportError as error:
        raise UserError(str(error)) from None
    except ExportError as error:
        raise RunError(str(error)) from None
    except OSError as error:
        raise UserError(f"cannot write the export: {describe_os_error(error)}") from None
    return path
