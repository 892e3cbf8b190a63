"""PNG curves of a run: cost, success rate and the task's metrics against iteration; paths of a task point."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from gps.task import Metric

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


def plot_task_paths(paths: Sequence[np.ndarray], goals: Sequence[np.ndarray], plots_dir: Path,
                    iteration: int, label: str) -> None:
    """Write ``paths.png``: top (x–y) and side (x–z) views of each condition's samples.

    Args:
        paths: per condition, world positions of the task's plotted point, (N, T, 3), metres.
        goals: per condition, where the point should end, (3,), metres.
        label: what the point is, for the title (e.g. ``"end-effector"``).
    """
    plt = _pyplot()
    from matplotlib.collections import LineCollection

    fig, axes = plt.subplots(1, 2, figsize=(10, 4.5))
    colours = condition_colours(len(paths))
    labelled = len(paths) <= MAX_LEGEND_CONDITIONS
    for view, (i, j) in zip(axes, ((0, 1), (0, 2))):
        # One collection per view: a 100-condition task draws 500 paths without 500 artists.
        segments = [path[n][:, [i, j]] for path in paths for n in range(path.shape[0])]
        segment_colours = [colours[m % len(colours)] for m, path in enumerate(paths) for _ in range(path.shape[0])]
        view.add_collection(LineCollection(segments, colors=segment_colours, alpha=0.6, linewidths=1))
        starts = np.concatenate([path[:, 0] for path in paths])
        view.scatter(starts[:, i], starts[:, j], c=[c for c in segment_colours], s=16, zorder=2)
        for m, goal in enumerate(goals):
            view.plot(goal[i], goal[j], "*", color=colours[m % len(colours)], markersize=14 if labelled else 8,
                      markeredgecolor="k", label=f"condition {m}" if labelled else None)
        view.autoscale_view()
    for view, (xlabel, ylabel) in zip(axes, (("x [m]", "y [m]"), ("x [m]", "z [m]"))):
        view.set_xlabel(xlabel)
        view.set_ylabel(ylabel)
        view.set_aspect("equal", adjustable="datalim")
        view.grid(True, alpha=0.3)
    if labelled:
        axes[0].legend(fontsize=8)
    fig.suptitle(f"{label} paths, iteration {iteration} (o start, * goal"
                 + ("" if labelled else f"; {len(paths)} conditions") + ")")
    fig.tight_layout()
    _save(fig, plots_dir / "paths.png")
    plt.close(fig)
