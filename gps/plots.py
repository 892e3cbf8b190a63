"""PNG curves of a run: cost and final distance against iteration, end-effector paths."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np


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


def plot_curves(records: Sequence[dict], plots_dir: Path, success_distance: float = 0.05) -> None:
    """Write ``cost.png`` and ``final_distance.png`` from ``metrics.jsonl`` records."""
    if not records:
        return
    plt = _pyplot()
    iterations = np.array([r["iteration"] for r in records])
    for key, label, filename in (("cost", "mean total cost", "cost.png"),
                                 ("final_distance", "final distance [m]", "final_distance.png")):
        values = np.array([r[key] for r in records], dtype=float)  # (iterations, M)
        fig, ax = plt.subplots(figsize=(6, 4))
        for m in range(values.shape[1]):
            ax.plot(iterations, values[:, m], marker="o", label=f"condition {m}")
        policy_key = f"policy_{key}"
        if all(policy_key in r for r in records):
            policy = np.array([r[policy_key] for r in records], dtype=float)
            ax.plot(iterations, policy.mean(axis=1), "k--", label="global policy (mean)")
        if key == "final_distance":
            ax.axhline(success_distance, color="grey", linestyle=":", label=f"{success_distance} m")
            ax.set_yscale("log")
        elif np.all(values > 0):
            ax.set_yscale("log")
        ax.set_xlabel("iteration")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        _save(fig, plots_dir / filename)
        plt.close(fig)


def plot_end_effector_paths(paths: Sequence[np.ndarray], targets: Sequence[np.ndarray], plots_dir: Path,
                            iteration: int) -> None:
    """Write ``ee_paths.png``: top (x–y) and side (x–z) views of each condition's samples.

    Args:
        paths: per condition, world positions of the end effector, (N, T, 3), metres.
        targets: per condition, the target position, (3,), metres.
    """
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.5))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for m, (path, target) in enumerate(zip(paths, targets)):
        colour = colours[m % len(colours)]
        for view, (i, j) in zip(axes, ((0, 1), (0, 2))):
            for n in range(path.shape[0]):
                view.plot(path[n, :, i], path[n, :, j], color=colour, alpha=0.6, linewidth=1,
                          label=f"condition {m}" if n == 0 else None)
            view.plot(path[:, 0, i], path[:, 0, j], "o", color=colour, markersize=4)
            view.plot(target[i], target[j], "*", color=colour, markersize=14, markeredgecolor="k")
    for view, (xlabel, ylabel) in zip(axes, (("x [m]", "y [m]"), ("x [m]", "z [m]"))):
        view.set_xlabel(xlabel)
        view.set_ylabel(ylabel)
        view.set_aspect("equal", adjustable="datalim")
        view.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"end-effector paths, iteration {iteration} (o start, * target)")
    fig.tight_layout()
    _save(fig, plots_dir / "ee_paths.png")
    plt.close(fig)
