"""The progress display: per-iteration tables on stdout, warnings on stderr even when quiet."""

from __future__ import annotations

import pytest

from gps.progress import ProgressDisplay

RECORD = {"iteration": 3, "episodes_total": 20, "seconds": {"total": 1.0}, "cost": [1.0], "final_distance": [0.1],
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
