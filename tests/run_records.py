"""What tests of whole runs share: a point-mass experiment folder and a run's metrics without timings."""

from __future__ import annotations

import json
from pathlib import Path


def point_mass_experiment(tmp_path: Path, algorithm: str, iterations: int) -> Path:
    """An experiment folder under ``tmp_path`` running ``algorithm`` on hyperparams/point_mass.py."""
    exp = tmp_path / f"exp_{algorithm}"
    exp.mkdir(exist_ok=True)
    (exp / "experiment.toml").write_text(f'task = "point_mass"\nalgorithm = "{algorithm}"\niterations = {iterations}\n')
    return exp


def metrics_without_seconds(run_dir: Path) -> list[dict]:
    """Each iteration's line of ``metrics.jsonl`` without ``seconds`` (timings differ between runs)."""
    return [{k: v for k, v in json.loads(line).items() if k != "seconds"}
            for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
