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


def test_tables_on_an_80_column_log_keep_every_digit_and_label():
    import io

    from rich.console import Console

    from gps.progress import ProgressDisplay

    buffer = io.StringIO()
    display = ProgressDisplay(console=Console(file=buffer, width=80, highlight=False))
    metrics = [{"name": "suite_return", "label": "suite return", "unit": "", "column": "suite return",
                "threshold": None, "log_scale": False},
               {"name": "final_distance", "label": "final distance", "unit": "m", "column": "dist",
                "threshold": 0.05, "log_scale": False}]
    summary = {"success_rate": 1.0, "mean_suite_return": 986.0123, "max_suite_return": 990.5,
               "mean_final_distance": 0.0123, "max_final_distance": 0.0234, "mean_cost": 12345.67}
    display.evaluation({"evaluated": "global_policy", "iteration": 14, "conditions": "test",
                        "episodes_per_condition": 3, "metrics": metrics, "per_condition": [summary],
                        "overall": summary})
    display.iteration({"iteration": 3, "episodes_total": 40, "cost": [1.5], "kl": [1.0], "kl_target": [1.0],
                       "eta": [0.1], "step_mult": [1.0],
                       "seconds": {"sampling": 12.34, "dynamics": 2.4, "cstep": 0.8, "sstep": 50.12, "policy_eval": 5.0,
                                   "checkpoint": 0.4, "total": 71.06}})
    text = buffer.getvalue()
    assert "986.0123" in text and "12345.67" in text and "…" not in text
    assert all(f"{name}={value}" in text for name, value in (("sampling", "12.34s"), ("policy_eval", "5.00s")))


def test_an_iteration_of_pi2_shows_what_it_records(capsys):
    """PI² fits no model and runs no C-step: its records have no kl, eta or step multiplier."""
    from gps.progress import ProgressDisplay

    ProgressDisplay().iteration({"iteration": 0, "episodes_total": 10, "cost": [3.0, 4.0], "success_rate": [0.0, 0.5],
                                 "pi2_weight_kl": [1.0, 1.0], "seconds": {"sampling": 1.0, "total": 2.0}})
    out = capsys.readouterr().out
    assert "PI² KL" in out and "eta" not in out and "50 %" in out
