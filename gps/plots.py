"""PNG curves of a run: cost, success rate and the task's metrics against iteration; paths of a task point."""

from __future__ import annotations

from pathlib import Path
from types import MappingProxyType
from typing import Sequence

import numpy as np

from gps.errors import deferred_interrupts
from gps.task import Metric, PlotsPaths

#: Up to this many conditions, each is drawn in its own colour with its own legend entry; beyond it
#: (a 100-condition task) they are thin grey lines under one entry, with their mean on top.
MAX_LEGEND_CONDITIONS = 10


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> None:
    """Save atomically: render to a temporary file, then rename."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=100)
    tmp.replace(path)


def condition_colours(count: int) -> list:
    """One distinct colour per condition: tab10 up to 10, tab20 up to 20, then evenly along viridis
    (the default cycle's 10 colours would repeat past the tenth condition)."""
    from matplotlib import colormaps

    if count <= 10:
        return [colormaps["tab10"](m) for m in range(count)]
    if count <= 20:
        return [colormaps["tab20"](m) for m in range(count)]
    return [colormaps["viridis"](x) for x in np.linspace(0.0, 1.0, count)]


def plot_curves(records: Sequence[dict], plots_dir: Path, metrics: Sequence[Metric] = ()) -> None:
    """Write ``cost.png``, ``success_rate.png`` and one ``<metric>.png`` per task metric from
    ``metrics.jsonl`` records, one line per condition (and the global policy's mean, when recorded)."""
    if not records:
        return
    plt = _pyplot()
    from matplotlib.ticker import MaxNLocator

    iterations = np.array([r["iteration"] for r in records])
    curves = [("cost", "mean total cost", None, False), ("success_rate", "success rate", None, False)]
    curves += [(m.name, f"{m.label} [{m.unit}]" if m.unit else m.label, m.threshold, m.log_scale) for m in metrics]
    for key, label, threshold, log_scale in curves:
        if not all(key in r for r in records):  # a run older than the key
            continue
        values = np.array([r[key] for r in records], dtype=float)  # (iterations, M)
        fig, ax = plt.subplots(figsize=(6, 4))
        if values.shape[1] <= MAX_LEGEND_CONDITIONS:
            colours = condition_colours(values.shape[1])
            for m in range(values.shape[1]):
                ax.plot(iterations, values[:, m], marker="o", color=colours[m], label=f"condition {m}")
        else:
            lines = ax.plot(iterations, values, color="grey", alpha=0.3, linewidth=0.8)
            lines[0].set_label(f"{values.shape[1]} conditions")
            ax.plot(iterations, values.mean(axis=1), color="C0", marker="o", label="mean over conditions")
        policy_key = f"policy_{key}"
        if all(policy_key in r for r in records):
            policy = np.array([r[policy_key] for r in records], dtype=float)
            ax.plot(iterations, policy.mean(axis=1), "k--", label="global policy (mean)")
        if threshold is not None:
            ax.axhline(threshold, color="grey", linestyle=":", label=f"success threshold {threshold:g}")
        if (key == "cost" or log_scale) and np.all(values > 0):
            ax.set_yscale("log")
        ax.set_xlabel("iteration")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))  # no ticks between iterations
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        _save(fig, plots_dir / f"{key}.png")
        plt.close(fig)


#: The axes a ``paths.png`` panel may have: a world coordinate, the time since the rollout's
#: start, or the distance from the plotted point to its goal.
PATH_AXES = MappingProxyType({"x": "x [m]", "y": "y [m]", "z": "z [m]", "time": "time [s]",
                              "distance": "distance to goal [m]"})

#: Top (x–y) and side (x–z) views: what a point moving in 3D shows best.
DEFAULT_PATH_VIEWS = (("x", "y"), ("x", "z"))


def check_path_views(views: Sequence[tuple[str, str]]) -> None:
    """ValueError unless ``views`` is a non-empty sequence of (horizontal, vertical) pairs of ``PATH_AXES``."""
    if not views:
        raise ValueError("a paths plot needs at least one view")
    for view in views:
        if len(view) != 2 or any(axis not in PATH_AXES for axis in view):
            raise ValueError(f"a paths view is two of {sorted(PATH_AXES)}, got {view!r}")


def _path_axis(paths: np.ndarray, goal: np.ndarray, axis: str, dt: float) -> np.ndarray:
    """One axis of a condition's paths (N, T, 3): (N, T) world coordinates, seconds or metres to the goal."""
    if axis == "time":
        return np.broadcast_to(np.arange(paths.shape[1]) * dt, paths.shape[:2])
    if axis == "distance":
        return np.linalg.norm(paths - goal, axis=-1)
    return paths[..., "xyz".index(axis)]


def plot_task_paths(paths: Sequence[np.ndarray], goals: Sequence[np.ndarray], plots_dir: Path,
                    iteration: int, label: str, policy_paths: Sequence[np.ndarray] | None = None,
                    views: Sequence[tuple[str, str]] = DEFAULT_PATH_VIEWS, dt: float = 1.0) -> None:
    """Write ``paths.png``: one panel per view of each condition's samples and, when given, of the
    global policy's noiseless rollouts (black, dashed).

    Args:
        paths: per condition, world positions of the task's plotted point, (N, T, 3), metres.
        goals: per condition, where the point should end, (3,), metres.
        label: what the point is, for the title (e.g. ``"end-effector"``).
        policy_paths: per condition, the same point along the global policy's rollouts, (N', T, 3),
            metres; None for a run without a global policy.
        views: each panel's (horizontal, vertical) axes, from ``PATH_AXES``.
        dt: seconds per step, for a ``"time"`` axis.
    """
    check_path_views(views)
    plt = _pyplot()
    from matplotlib.collections import LineCollection

    fig, axes = plt.subplots(1, len(views), figsize=(5 * len(views), 4.5), squeeze=False)
    axes = axes[0]
    colours = condition_colours(len(paths))
    labelled = len(paths) <= MAX_LEGEND_CONDITIONS
    for view, (i, j) in zip(axes, views):
        def segments(batches):  # one (T, 2) line per rollout
            return [np.stack([_path_axis(p, goal, i, dt)[n], _path_axis(p, goal, j, dt)[n]], axis=-1)
                    for p, goal in zip(batches, goals) for n in range(p.shape[0])]

        # One collection per view: a 100-condition task draws 500 paths without 500 artists.
        segment_colours = [colours[m % len(colours)] for m, path in enumerate(paths) for _ in range(path.shape[0])]
        lines = segments(paths)
        view.add_collection(LineCollection(lines, colors=segment_colours, alpha=0.6, linewidths=1))
        starts = np.stack([line[0] for line in lines])
        view.scatter(starts[:, 0], starts[:, 1], c=segment_colours, s=16, zorder=2)
        if policy_paths is not None:
            view.add_collection(LineCollection(segments(policy_paths), colors="k", linestyles="--", linewidths=1.5,
                                               zorder=3, label="global policy (noiseless)"))
        if i in "xyz" and j in "xyz":
            for m, goal in enumerate(goals):
                view.plot(goal["xyz".index(i)], goal["xyz".index(j)], "*", color=colours[m % len(colours)],
                          markersize=14 if labelled else 8, markeredgecolor="k",
                          label=f"condition {m}" if labelled else None)
            view.set_aspect("equal", adjustable="datalim")
        view.autoscale_view()
        if j == "distance":
            view.set_ylim(bottom=0.0)
        view.set_xlabel(PATH_AXES[i])
        view.set_ylabel(PATH_AXES[j])
        view.grid(True, alpha=0.3)
    if labelled or policy_paths is not None:
        axes[0].legend(fontsize=8)
    fig.suptitle(f"{label} paths, iteration {iteration} (o start, * goal"
                 + ("" if policy_paths is None else "; dashed: the global policy")
                 + ("" if labelled else f"; {len(paths)} conditions") + ")")
    fig.tight_layout()
    _save(fig, plots_dir / "paths.png")
    plt.close(fig)


def plot_iteration(task, records: Sequence[dict], plots_dir: Path, iteration: int, samples: Sequence,
                   policy_samples: Sequence | None) -> None:
    """A run's plots after an iteration: the learning curves of ``records`` and, for a task that plots
    them (``gps.task.PlotsPaths``), the iteration's paths: its samples' (one batch per condition) and,
    for a run with a global policy, its noiseless rollouts behind the ``policy_*`` figures
    (``policy_samples``; no extra rollouts)."""
    with deferred_interrupts():  # the first call imports matplotlib's extension modules
        plot_curves(records, plots_dir, task.metric_specs)
        if isinstance(task, PlotsPaths):

            def paths(batches):
                return None if batches is None else [task.plotted_paths(b, m) for m, b in enumerate(batches)]

            goals = [task.plotted_goal(m) for m in range(len(samples))]
            plot_task_paths(paths(samples), goals, plots_dir, iteration, task.path_label,
                            policy_paths=paths(policy_samples), views=task.path_views, dt=task.agent.dt)
