"""What the benchmarks that train in-process share: a timed run of an experiment folder, and a run's metrics."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Sequence

from gps.experiment import ExperimentConfig, load_experiment
from gps.progress import ProgressDisplay
from gps.runner import start_run


def read_metrics(run_dir: Path) -> list[dict]:
    """Each iteration's record of ``run_dir/metrics.jsonl``, timings included."""
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


def timed_run(experiment: Path, run_dir: Path, seed: int, iterations: int | None = None,
              overrides: Sequence[str] = ()) -> tuple[ExperimentConfig, list[dict], float]:
    """``gps run experiment --out run_dir --seed seed`` (``--iterations``, ``--set`` overrides), quietly, in
    this process; the experiment's config, each iteration's metrics record and the run's wall time, s."""
    config, applied = load_experiment(experiment, overrides, iterations=iterations, seed=seed)
    started = time.perf_counter()
    start_run(config, run_dir, applied, experiment, ProgressDisplay(quiet=True))
    wall = time.perf_counter() - started
    return config, read_metrics(run_dir), wall
