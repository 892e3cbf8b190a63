"""The run's plots: a colour per condition, whole-number iteration ticks."""

from __future__ import annotations

import numpy as np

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
