"""The progress display: per-iteration tables on stdout, warnings on stderr even when quiet."""

from __future__ import annotations

import pytest

from gps.progress import ProgressDisplay
from gps.task import Metric

RECORD = {"iteration": 3, "episodes_total": 20, "seconds": {"total": 1.0}, "cost": [1.0], "final_distance": [0.1],
          "success_rate": [0.4],
          "kl": [1.0], "kl_target": [1.0], "eta": [1.0], "step_mult": [1.0]}


@pytest.mark.parametrize("quiet", [False, True])
def test_warnings_of_an_iteration_reach_stderr(capsys, quiet):
    ProgressDisplay(quiet=quiet).iteration({**RECORD, "warnings": ["condition 0: kept its reference controller"]})
    out, err = capsys.readouterr()
    assert err == "gps: warning: iteration 3: condition 0: kept its reference controller\n"
    assert ("kl/target" in out) != quiet


def test_an_iteration_without_warnings_prints_none(capsys):
    ProgressDisplay(quiet=True).iteration(RECORD)
    assert capsys.readouterr() == ("", "")


def test_the_table_shows_the_tasks_metrics_and_success(capsys):
    distance = Metric("final_distance", "final distance", "m", "dist")
    ProgressDisplay().iteration({**RECORD, "policy_final_distance": [0.25]}, (distance,))
    out = capsys.readouterr().out
    for text in ("dist [m]", "0.1000", "success", "40 %", "policy dist [m]", "0.2500"):
        assert text in out, out
    ProgressDisplay().iteration(RECORD)  # without metrics: cost, success and the step figures only
    out = capsys.readouterr().out
    assert "dist [m]" not in out and "kl/target" in out


def test_a_metric_must_be_named_as_a_key():
    with pytest.raises(ValueError, match="name"):
        Metric("final distance", "final distance", "m", "dist")
    with pytest.raises(ValueError, match="threshold"):
        Metric("depth", "depth", "m", "depth", threshold=float("nan"))


def test_every_algorithm_names_the_phases_its_spinner_shows():
    from gps.algorithms import algorithm_class, algorithm_classes

    assert all(isinstance(cls.phases, str) and cls.phases for _, cls in algorithm_classes().values())
    assert "S-step" not in algorithm_class("traj_opt").phases  # it trains no global policy
    assert all("S-step" in algorithm_class(name).phases for name in ("mdgps", "badmm", "pilqr_mdgps"))
