"""The command line end to end on the point-mass task: outputs, resume, and bad input."""

from __future__ import annotations

import hashlib
import json
import textwrap
from pathlib import Path

import numpy as np
import pytest

import hyperparams
from gps.cli import main

REQUIRED_KEYS = {"iteration", "episodes_total", "env_steps_total", "cost", "final_distance", "kl", "kl_target",
                 "eta", "step_mult", "seconds"}


def write_experiment(folder: Path, body: str = "") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "experiment.toml").write_text('task = "point_mass"\nalgorithm = "traj_opt"\niterations = 3\n' + body)
    return folder


def write_raw(folder: Path, text: str) -> Path:
    folder.mkdir(parents=True)
    (folder / "experiment.toml").write_text(text)
    return folder


def tree_digest(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def read_metrics(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


def strip_seconds(records):
    return [{k: v for k, v in r.items() if k != "seconds"} for r in records]


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("cli")
    exp = write_experiment(root / "exp")
    run_dir = root / "run"
    assert main(["--quiet", "run", str(exp), "--out", str(run_dir), "--seed", "3"]) == 0
    return run_dir


def test_run_writes_metrics_checkpoints_and_plots(finished_run):
    records = read_metrics(finished_run)
    assert [r["iteration"] for r in records] == [0, 1, 2]
    for record in records:
        assert REQUIRED_KEYS <= set(record)
        assert {"sampling", "dynamics", "cstep", "total"} <= set(record["seconds"])
        assert len(record["cost"]) == len(record["final_distance"]) == len(record["kl"]) == 2
    assert records[-1]["episodes_total"] == 3 * 2 * 5
    assert records[-1]["env_steps_total"] == 3 * 2 * 5 * 40
    for name in ("cost.png", "final_distance.png", "ee_paths.png"):
        assert (finished_run / "plots" / name).stat().st_size > 1000
    checkpoint = finished_run / "checkpoints" / "iteration_0002"
    with np.load(checkpoint / "state.npz", allow_pickle=False) as arrays:
        assert "controller/0/K" in arrays.files
    assert json.loads((checkpoint / "iteration.json").read_text())["iteration"] == 2


def test_resume_matches_uninterrupted_run(tmp_path, finished_run):
    exp = write_experiment(tmp_path / "exp")
    run_dir = tmp_path / "run"
    assert main(["--quiet", "run", str(exp), "--out", str(run_dir), "--seed", "3", "--iterations", "1"]) == 0
    assert main(["--quiet", "resume", str(run_dir), "--iterations", "3"]) == 0
    assert strip_seconds(read_metrics(run_dir)) == strip_seconds(read_metrics(finished_run))


def test_resume_with_nothing_left_to_do(finished_run, capsys):
    before = tree_digest(finished_run)
    assert main(["resume", str(finished_run), "--iterations", "2"]) == 0
    assert tree_digest(finished_run) == before


def run_cli(argv, capsys) -> tuple[int, str]:
    code = main(argv)
    err = capsys.readouterr().err.strip()
    return code, err


@pytest.mark.parametrize("make, expected", [
    (lambda root: root / "missing", "does not exist"),
    (lambda root: (root / "empty").mkdir() or root / "empty", "has no experiment.toml"),
    (lambda root: write_experiment(root / "typo", "\n[set]\n\"task.samples_per_conditon\" = 4\n"),
     "unknown key 'samples_per_conditon'"),
    (lambda root: write_experiment(root / "type", "\n[set]\n\"task.samples_per_condition\" = \"five\"\n"),
     "expected an integer"),
    (lambda root: write_experiment(root / "topkey", "itrations = 3\n"), "unknown key 'itrations'"),
    (lambda root: write_raw(root / "badtoml", "task = "), "not valid TOML"),
])
def test_bad_experiment_is_one_line_exit_2(tmp_path, capsys, make, expected):
    exp = make(tmp_path)
    code, err = run_cli(["run", str(exp), "--out", str(tmp_path / "out")], capsys)
    assert code == 2
    assert expected in err and "Traceback" not in err and len(err.splitlines()) == 1
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("assignment, expected", [
    ("algorithm.step_size.base_kl_stp=1", "unknown key 'base_kl_stp'"),
    ("algorithm.step_size.base_kl_step=-1", "base_kl_step"),
    ("task.samples_per_condition=abc", "expected an integer"),
    ("noequals", "KEY=VALUE"),
])
def test_invalid_set_is_one_line_exit_2(tmp_path, capsys, assignment, expected):
    exp = write_experiment(tmp_path / "exp")
    code, err = run_cli(["run", str(exp), "--out", str(tmp_path / "out"), "--set", assignment], capsys)
    assert code == 2 and expected in err and len(err.splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_hyperparameter_file_with_unknown_key_or_wrong_type(tmp_path, capsys, monkeypatch):
    package = tmp_path / "extra_hyperparams"
    package.mkdir()
    (package / "typo_task.py").write_text(textwrap.dedent("""
        from agents.linear_system import PointMassTaskConfig
        from gps.algorithms.traj_opt import TrajOptConfig
        task = PointMassTaskConfig(samples_per_conditon=4)
        algorithms = {"traj_opt": TrajOptConfig()}
    """))
    (package / "wrong_type_task.py").write_text(textwrap.dedent("""
        from agents.linear_system import PointMassTaskConfig
        from gps.algorithms.traj_opt import TrajOptConfig
        task = PointMassTaskConfig(noise_smoothing="wide")
        algorithms = {"traj_opt": TrajOptConfig()}
    """))
    monkeypatch.setattr(hyperparams, "__path__", list(hyperparams.__path__) + [str(package)])
    for name, expected in (("typo_task", "samples_per_conditon"), ("wrong_type_task", "noise_smoothing")):
        exp = tmp_path / name
        exp.mkdir()
        (exp / "experiment.toml").write_text(f'task = "{name}"\nalgorithm = "traj_opt"\n')
        code, err = run_cli(["run", str(exp), "--out", str(tmp_path / "out")], capsys)
        assert code == 2 and expected in err and len(err.splitlines()) == 1, err


def test_existing_run_folder_is_not_overwritten(finished_run, tmp_path, capsys):
    exp = write_experiment(tmp_path / "exp")
    before = tree_digest(finished_run)
    code, err = run_cli(["run", str(exp), "--out", str(finished_run)], capsys)
    assert code == 2 and "already exists" in err
    assert tree_digest(finished_run) == before


def copy_run(source: Path, target: Path) -> Path:
    import shutil

    shutil.copytree(source, target)
    return target


def test_corrupt_checkpoint_on_resume(finished_run, tmp_path, capsys):
    run_dir = copy_run(finished_run, tmp_path / "run")
    (run_dir / "checkpoints" / "iteration_0002" / "state.npz").write_bytes(b"not a zip file")
    before = tree_digest(run_dir)
    code, err = run_cli(["resume", str(run_dir), "--iterations", "4"], capsys)
    assert code == 2 and "corrupt" in err and len(err.splitlines()) == 1
    assert tree_digest(run_dir) == before


def test_missing_checkpoint_on_resume(finished_run, tmp_path, capsys):
    import shutil

    run_dir = copy_run(finished_run, tmp_path / "run")
    shutil.rmtree(run_dir / "checkpoints" / "iteration_0002")
    before = tree_digest(run_dir)
    code, err = run_cli(["resume", str(run_dir), "--iterations", "4"], capsys)
    assert code == 2 and "missing" in err
    assert tree_digest(run_dir) == before


def test_resume_of_a_folder_that_is_not_a_run(tmp_path, capsys):
    code, err = run_cli(["resume", str(tmp_path)], capsys)
    assert code == 2 and "config.json" in err


def test_debug_shows_traceback(tmp_path):
    with pytest.raises(Exception):
        main(["--debug", "run", str(tmp_path / "missing")])


def test_unknown_camera_is_one_line_exit_2(tmp_path, capsys):
    exp = Path(__file__).resolve().parents[1] / "experiments" / "arm_reach"
    code, err = run_cli(["run", str(exp), "--out", str(tmp_path / "out"),
                         "--set", 'task.agent.camera={"height": 32, "width": 32, "camera": "nope"}'], capsys)
    assert code == 2 and "camera 'nope' is not in the model" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "out").exists()
