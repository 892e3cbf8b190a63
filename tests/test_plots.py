"""The run's plots: a colour per condition, whole-number iteration ticks."""

from __future__ import annotations

import numpy as np
import pytest

from gps.plots import condition_colours, plot_curves


def test_conditions_get_distinct_colours_past_the_default_ten():
    for count in (4, 16, 100):
        colours = condition_colours(count)
        assert len(colours) == count and len({tuple(np.round(c, 6)) for c in colours}) == count


def test_iteration_ticks_are_whole_numbers(tmp_path, monkeypatch):
    import matplotlib.pyplot as plt

    ticks = {}
    close = plt.close

    def keep_ticks(fig):
        axes = fig.axes[0]
        low, high = axes.get_xlim()
        ticks[len(ticks)] = [t for t in axes.get_xticks() if low <= t <= high]
        close(fig)

    monkeypatch.setattr(plt, "close", keep_ticks)
    records = [{"iteration": i, "cost": [1.0 + i, 2.0], "success_rate": [0.0, 0.5]} for i in range(3)]
    plot_curves(records, tmp_path)
    assert (tmp_path / "cost.png").is_file() and ticks
    assert all(float(t).is_integer() for values in ticks.values() for t in values)


def _paths_figures(monkeypatch) -> list:
    """The axes of each figure ``plot_task_paths`` closes, kept for inspection."""
    import matplotlib.pyplot as plt

    kept = []
    close = plt.close

    def keep(fig):
        kept.append([(axes.get_xlabel(), axes.get_ylabel(), list(axes.collections), axes.get_legend())
                     for axes in fig.axes])
        close(fig)

    monkeypatch.setattr(plt, "close", keep)
    return kept


def _dark_pixels(png) -> int:
    from PIL import Image

    pixels = np.asarray(Image.open(png).convert("RGB"), dtype=int)
    return int((pixels.max(axis=-1) < 60).sum())


def _arc(offset: float, n: int = 3) -> np.ndarray:
    """n paths of 20 steps from (offset, 0.3, 0.4) along an arc, (n, 20, 3)."""
    s = np.linspace(0.0, 1.0, 20)
    path = np.stack([offset + 0.2 * s, 0.3 * np.cos(2 * s), 0.4 + 0.1 * np.sin(3 * s)], axis=-1)
    return path + 0.01 * np.arange(n)[:, None, None]


def test_paths_show_the_global_policys_rollouts_dashed_and_labelled(tmp_path, monkeypatch):
    from gps.plots import plot_task_paths

    kept = _paths_figures(monkeypatch)
    paths = [_arc(0.0), _arc(0.3)]
    goals = [p[0, -1] for p in paths]
    plot_task_paths(paths, goals, tmp_path / "local", 2, "end-effector")
    policy = [_arc(0.05, n=1) - [0, 0.1, 0.05], _arc(0.35, n=1) - [0, 0.1, 0.05]]
    plot_task_paths(paths, goals, tmp_path / "policy", 2, "end-effector", policy_paths=policy)
    (without,), (with_policy,) = [[panel for panel in figure][:1] for figure in kept]
    labels = [t.get_text() for t in with_policy[3].get_texts()]
    assert "global policy (noiseless)" in labels and "global policy (noiseless)" not in \
        [t.get_text() for t in without[3].get_texts()]
    dashed = [c for c in with_policy[2] if c.get_label() == "global policy (noiseless)"]
    assert len(dashed) == 1 and len(dashed[0].get_segments()) == 2
    assert dashed[0].get_linestyle()[0][1] is not None  # a dash pattern, not a solid line
    np.testing.assert_allclose(dashed[0].get_segments()[1], policy[1][0][:, :2])  # the top view: x and y
    # The policy's black dashes are in the image, beyond the axes' own black frame and text.
    assert _dark_pixels(tmp_path / "policy" / "paths.png") > _dark_pixels(tmp_path / "local" / "paths.png") + 200


def test_paths_views_against_time_and_distance(tmp_path, monkeypatch):
    from gps.plots import plot_task_paths

    kept = _paths_figures(monkeypatch)
    paths = [_arc(0.0)]
    goal = np.array([0.25, 0.0, 0.4])
    plot_task_paths(paths, [goal], tmp_path, 0, "block centre", views=(("x", "y"), ("time", "distance")), dt=0.05)
    (top, against_time), = kept
    assert top[:2] == ("x [m]", "y [m]") and against_time[:2] == ("time [s]", "distance to goal [m]")
    lines = against_time[2][0].get_segments()
    np.testing.assert_allclose(lines[2][:, 0], 0.05 * np.arange(20))
    np.testing.assert_allclose(lines[2][:, 1], np.linalg.norm(paths[0][2] - goal, axis=-1))
    for bad in ((), (("x", "w"),), (("x", "y", "z"),)):
        with pytest.raises(ValueError, match="view"):
            plot_task_paths(paths, [goal], tmp_path, 0, "block centre", views=bad)
