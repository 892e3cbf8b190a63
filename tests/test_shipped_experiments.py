"""Every shipped experiment runs its first iteration exactly as a user types it: ``gps run NAME`` with
the progress display on (not ``--quiet``), in a fresh interpreter, so that no experiment folder can
break unnoticed (a hyperparameter file that no longer builds, a display that crashes on a metric)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from gps.experiment import shipped_experiment_names

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name", shipped_experiment_names())
def test_a_shipped_experiment_runs_one_iteration_as_typed(name, tmp_path):
    run_dir = tmp_path / "run"
    environment = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "COLUMNS": "100"}
    result = subprocess.run([sys.executable, "-m", "gps.cli", "run", name, "--iterations", "1", "--out", str(run_dir)],
                            cwd=tmp_path, env=environment, capture_output=True, text=True, timeout=1200)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "iteration 0" in result.stdout or "iteration 0" in result.stderr
    assert (run_dir / "metrics.jsonl").read_text().count("\n") == 1
    assert (run_dir / "progress.csv").is_file() and (run_dir / "checkpoints" / "iteration_0000").is_dir()


def test_every_shipped_experiment_is_tested():
    assert len(shipped_experiment_names()) == len(list((REPO / "experiments").glob("*/experiment.toml"))) >= 10
