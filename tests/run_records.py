"""What tests of whole runs share: an experiment folder, a run of it, and a run's metrics (with or without
timings)."""

from __future__ import annotations

import json
from pathlib import Path


def experiment_folder(tmp_path: Path, task: str, algorithm: str, iterations: int, settings: dict | None = None,
                      name: str = "exp") -> Path:
    """An experiment folder ``tmp_path/name`` running ``algorithm`` on ``hyperparams/<task>.py``, with
    ``settings`` (dotted key -> number or string) as its ``[set]`` table."""
    exp = tmp_path / name
    exp.mkdir(exist_ok=True)
    lines = [f'task = "{task}"', f'algorithm = "{algorithm}"', f"iterations = {iterations}"]
    if settings:
        lines += ["[set]"] + [f'"{key}" = {json.dumps(value)}' for key, value in settings.items()]
    (exp / "experiment.toml").write_text("\n".join(lines) + "\n")
    return exp


def point_mass_experiment(tmp_path: Path, algorithm: str, iterations: int) -> Path:
    """An experiment folder under ``tmp_path`` running ``algorithm`` on hyperparams/point_mass.py."""
    return experiment_folder(tmp_path, "point_mass", algorithm, iterations, name=f"exp_{algorithm}")


def run_metrics(run_dir: Path) -> list[dict]:
    """Each iteration's line of ``metrics.jsonl``."""
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


def run_experiment(exp: Path, run_dir: Path) -> list[dict]:
    """``gps --quiet run exp --out run_dir``, which must exit 0; each iteration's line of its ``metrics.jsonl``."""
    from gps.cli import main

    assert main(["--quiet", "run", str(exp), "--out", str(run_dir)]) == 0
    return run_metrics(run_dir)


def straight_and_resumed(tmp_path: Path, exp: Path, iterations: int) -> tuple[Path, Path, list[dict]]:
    """``exp`` run straight to ``iterations`` into ``tmp_path/straight``, and run for one iteration into
    ``tmp_path/resumed`` then resumed to ``iterations``; the two must record the same ``iterations``
    iterations (timings aside). The two run folders and the straight run's records without timings."""
    from gps.cli import main

    straight, resumed = tmp_path / "straight", tmp_path / "resumed"
    assert main(["--quiet", "run", str(exp), "--out", str(straight), "--iterations", str(iterations)]) == 0
    assert main(["--quiet", "run", str(exp), "--out", str(resumed), "--iterations", "1"]) == 0
    assert main(["--quiet", "resume", str(resumed), "--iterations", str(iterations)]) == 0
    history = metrics_without_seconds(straight)
    assert len(history) == iterations and metrics_without_seconds(resumed) == history
    return straight, resumed, history


def refused_point_mass_setting(tmp_path: Path, capsys, algorithm: str, override: str) -> str:
    """``gps run`` of ``algorithm`` on the point mass with ``--set override``, which must be refused: exit 2,
    one ``gps: error:`` line on stderr and no run folder. That line."""
    from gps.cli import main

    exp = point_mass_experiment(tmp_path, algorithm, 1)
    code = main(["--quiet", "run", str(exp), "--out", str(tmp_path / "run"), "--set", override])
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.startswith("gps: error: ") and len(err.splitlines()) == 1, err
    assert not (tmp_path / "run").exists()
    return err


def metrics_without_seconds(run_dir: Path) -> list[dict]:
    """Each iteration's line of ``metrics.jsonl`` without ``seconds`` (timings differ between runs)."""
    return [{k: v for k, v in json.loads(line).items() if k != "seconds"}
            for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


def short_seeded_run_evaluated(tmp_path: Path, experiment: str, conditions: str) -> dict:
    """One short iteration of a shipped experiment whose conditions are simulator seeds (dm_control,
    gymnasium: 2 training seeds, 1 held-out, T = 10, 2 samples) through the command line, then
    ``gps eval --conditions conditions``; the evaluation's record."""
    from gps.cli import main

    run_dir = tmp_path / "run"
    sets = ["--set", "task.agent.T=10", "--set", "task.agent.seeds=[0,1]", "--set", "task.test_seeds=[1000]",
            "--set", "task.samples_per_condition=2"]
    if experiment.endswith("mdgps"):
        sets += ["--set", "algorithm.policy.sstep.iterations=20"]
    experiments = Path(__file__).resolve().parents[1] / "experiments"
    assert main(["--quiet", "run", str(experiments / experiment), "--iterations", "1", "--out", str(run_dir),
                 *sets]) == 0
    assert main(["--quiet", "eval", str(run_dir), "--conditions", conditions]) == 0
    return json.loads((run_dir / "eval.json").read_text())
