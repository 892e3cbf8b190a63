"""The command line end to end on the point-mass task: outputs, resume, and bad input."""

from __future__ import annotations

import hashlib
import json
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import hyperparams
from gps.cli import main

REQUIRED_KEYS = {"iteration", "episodes_total", "env_steps_total", "cost", "final_distance", "success_rate", "kl",
                 "kl_target", "eta", "step_mult", "seconds"}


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
        # The fraction of the iteration's samples within the point mass's success distance of the origin
        # (5 samples per condition); final_distance is their mean, so success at every sample bounds it.
        assert all(rate in (0.0, 0.2, 0.4, 0.6, 0.8, 1.0) for rate in record["success_rate"])
        for rate, distance in zip(record["success_rate"], record["final_distance"]):
            assert rate < 1.0 or distance < 0.05
    assert records[-1]["episodes_total"] == 3 * 2 * 5
    assert records[-1]["env_steps_total"] == 3 * 2 * 5 * 40
    assert records[0]["success_rate"] == [0.0, 0.0]  # the initial controllers start 0.58 and 0.72 m away
    for name in ("cost.png", "success_rate.png", "final_distance.png", "paths.png"):
        assert (finished_run / "plots" / name).stat().st_size > 1000
    checkpoint = finished_run / "checkpoints" / "iteration_0002"
    with np.load(checkpoint / "state.npz", allow_pickle=False) as arrays:
        assert "local/controller/0/K" in arrays.files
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
    ("algorithm.local.step_size.base_kl_stp=1", "unknown key 'base_kl_stp'"),
    ("algorithm.local.step_size.base_kl_step=-1", "base_kl_step"),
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


# A run folder is never left unrecoverable: full disks and interrupts at any point.


def final_state(run_dir: Path):
    checkpoint = sorted((run_dir / "checkpoints").glob("iteration_*"))[-1]
    with np.load(checkpoint / "state.npz", allow_pickle=False) as archive:
        arrays = {key: archive[key] for key in archive.files}
    return checkpoint.name, arrays, json.loads((checkpoint / "state.json").read_text())


def temporaries(run_dir: Path) -> list[Path]:
    from gps.io import is_temporary

    return [path for path in run_dir.rglob("*") if is_temporary(path.name)]


def assert_same_run(run_dir: Path, reference: Path) -> None:
    """Metrics (but for wall-clock seconds) and the final checkpoint's state equal the reference's."""
    assert strip_seconds(read_metrics(run_dir)) == strip_seconds(read_metrics(reference))
    name, arrays, meta = final_state(run_dir)
    reference_name, reference_arrays, reference_meta = final_state(reference)
    assert name == reference_name and meta == reference_meta and arrays.keys() == reference_arrays.keys()
    for key, value in arrays.items():
        assert value.dtype == reference_arrays[key].dtype and np.array_equal(value, reference_arrays[key]), key
    assert not temporaries(run_dir)


def start(tmp_path, capsys, *extra) -> tuple[Path, int, str]:
    exp = write_experiment(tmp_path / "exp")
    run_dir = tmp_path / "run"
    code, err = run_cli(["--quiet", "run", str(exp), "--out", str(run_dir), "--seed", "3", *extra], capsys)
    return run_dir, code, err


def resume_to_3(run_dir: Path, capsys) -> None:
    code, err = run_cli(["--quiet", "resume", str(run_dir), "--iterations", "3"], capsys)
    assert code == 0, err


def full_disk_at(monkeypatch, fragment: str, name: str) -> None:
    """Make the atomic write of file ``name`` in a path containing ``fragment`` fail with ENOSPC."""
    import errno

    import gps.io

    real = gps.io.atomic_write_bytes

    def failing(path, data):
        if fragment in str(path) and Path(path).name == name:
            raise OSError(errno.ENOSPC, "No space left on device", str(path))
        return real(path, data)

    monkeypatch.setattr(gps.io, "atomic_write_bytes", failing)


@pytest.mark.parametrize("fragment, name, completed", [
    ("iteration_0001.tmp", "state.json", "1 completed iteration(s) are kept"),
    ("iteration_0000.tmp", "state.npz", "no iteration completed"),
])
def test_full_disk_mid_run_is_a_run_failure_and_resumes(tmp_path, capsys, monkeypatch, finished_run, fragment, name,
                                                        completed):
    full_disk_at(monkeypatch, fragment, name)
    run_dir, code, err = start(tmp_path, capsys)
    assert code == 1 and len(err.splitlines()) == 1, err
    assert "No space left on device" in err and fragment in err and completed in err and "gps resume" in err
    assert not temporaries(run_dir)
    monkeypatch.undo()
    resume_to_3(run_dir, capsys)
    assert_same_run(run_dir, finished_run)


def test_short_write_of_metrics_leaves_no_half_line(tmp_path, capsys, monkeypatch, finished_run):
    import os

    real_write, calls = os.write, []

    def short_write(fd, data):  # the second metrics line: half of it, as on a full disk
        if os.readlink(f"/proc/self/fd/{fd}").endswith("metrics.jsonl"):
            calls.append(len(data))
            if len(calls) == 2:
                return real_write(fd, data[: len(data) // 2])
        return real_write(fd, data)

    if not Path("/proc/self/fd").is_dir():
        pytest.skip("needs /proc/self/fd to tell the metrics file's descriptor")
    monkeypatch.setattr(os, "write", short_write)
    run_dir, code, err = start(tmp_path, capsys)
    monkeypatch.undo()
    assert code == 1 and "metrics.jsonl" in err and len(err.splitlines()) == 1, err
    assert [r["iteration"] for r in read_metrics(run_dir)] == [0]
    resume_to_3(run_dir, capsys)
    assert_same_run(run_dir, finished_run)


def test_full_disk_writing_the_config_writes_nothing(tmp_path, capsys, monkeypatch):
    full_disk_at(monkeypatch, "run", "config.json")
    run_dir, code, err = start(tmp_path, capsys)
    assert code == 2 and "cannot create run folder" in err and "No space left on device" in err, err
    assert not run_dir.exists()


def test_interrupt_before_iteration_0_completes_is_resumable(tmp_path, capsys, monkeypatch, finished_run):
    from gps.runner import Run

    def interrupted(self, state, iteration):
        raise KeyboardInterrupt

    monkeypatch.setattr(Run, "sample", interrupted)
    run_dir, code, err = start(tmp_path, capsys)
    monkeypatch.undo()
    assert code == 130 and len(err.splitlines()) == 1, err
    assert f"no iteration completed; 'gps resume {run_dir}' starts it again" in err
    assert (run_dir / "config.json").is_file() and not temporaries(run_dir)
    code, err = run_cli(["run", str(tmp_path / "exp"), "--out", str(run_dir)], capsys)
    assert code == 2 and f"use 'gps resume {run_dir}'" in err
    resume_to_3(run_dir, capsys)
    assert_same_run(run_dir, finished_run)


def test_sigterm_while_saving_a_checkpoint_is_a_clean_exit(tmp_path, capsys, monkeypatch, finished_run):
    import signal

    import gps.run_folder

    real = gps.run_folder.atomic_write_json

    def terminated(path, obj):  # the checkpoint's arrays are written, its marker is next
        if Path(path).parent.name == "iteration_0001.tmp":
            signal.raise_signal(signal.SIGTERM)
        return real(path, obj)

    monkeypatch.setattr(gps.run_folder, "atomic_write_json", terminated)
    run_dir, code, err = start(tmp_path, capsys)
    monkeypatch.undo()
    assert code == 143 and len(err.splitlines()) == 1, err
    assert f"interrupted (SIGTERM); 1 completed iteration is saved in {run_dir}" in err
    assert not temporaries(run_dir) and [r["iteration"] for r in read_metrics(run_dir)] == [0]
    resume_to_3(run_dir, capsys)
    assert_same_run(run_dir, finished_run)


def test_sigint_after_two_iterations_says_two_are_saved(tmp_path, capsys, monkeypatch, finished_run):
    import signal

    from gps.runner import Run

    real = Run.sample

    def sample(self, state, iteration):
        if iteration == 2:
            signal.raise_signal(signal.SIGINT)
        return real(self, state, iteration)

    monkeypatch.setattr(Run, "sample", sample)
    run_dir, code, err = start(tmp_path, capsys)
    monkeypatch.undo()
    assert code == 130 and "interrupted (SIGINT); 2 completed iterations are saved" in err, err
    resume_to_3(run_dir, capsys)
    assert_same_run(run_dir, finished_run)


def test_resume_ignores_and_removes_what_a_kill_left(tmp_path, capsys, finished_run):
    run_dir, code, err = start(tmp_path, capsys, "--iterations", "1")
    assert code == 0, err
    leftovers = [run_dir / "checkpoints" / "iteration_0001.tmp" / "state.npz", run_dir / ".metrics.jsonl.tmp-99999",
                 run_dir / "plots" / ".cost.tmp.png", run_dir / "checkpoints" / "iteration_0001" / "state.npz"]
    for path in leftovers:  # the last: a checkpoint written before a kill took its metrics line
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(b"partial")
    resume_to_3(run_dir, capsys)
    assert_same_run(run_dir, finished_run)


def test_run_into_a_folder_holding_only_temporaries(tmp_path, capsys):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / ".config.json.tmp-12345").write_text("{")  # killed while writing its config
    _, code, err = start(tmp_path, capsys, "--iterations", "1")
    assert code == 0, err
    assert not temporaries(run_dir) and len(read_metrics(run_dir)) == 1


def test_global_flags_after_the_command(tmp_path, capsys):
    exp = write_experiment(tmp_path / "exp")
    assert main(["run", str(exp), "--out", str(tmp_path / "run"), "--iterations", "1", "--quiet"]) == 0
    assert capsys.readouterr().out == ""
    assert main(["resume", str(tmp_path / "run"), "--quiet", "--iterations", "1"]) == 0
    assert capsys.readouterr().out == ""


def test_a_table_override_changes_only_the_fields_it_names(tmp_path):
    from gps.experiment import load_experiment
    from hyperparams.arm_reach import CENTRE_POINT_ONLY

    exp = Path(__file__).resolve().parents[1] / "experiments" / "arm_reach"
    config, _ = load_experiment(exp, ["task.ee_running={'l1': 0.2}"])
    assert config.task.ee_running.l1 == 0.2 and config.task.ee_running.l2 == 10.0
    assert config.task.ee_running.point_weights == CENTRE_POINT_ONLY
    assert config.task.ee_final.l1 == 1.0
    dotted = write_experiment(tmp_path / "dotted", "\n[set]\ntask.samples_per_condition = 4\n")  # a TOML table
    config, _ = load_experiment(dotted)
    assert config.task.samples_per_condition == 4 and config.task.system.T == 40


def test_a_non_finite_metric_fails_the_run_and_is_not_recorded(tmp_path, capsys, monkeypatch):
    from agents.linear_system import PointMassTask

    real = PointMassTask.metrics
    calls = []

    def metrics(self, samples):  # NaN from the second iteration on (metrics.jsonl cannot hold it)
        calls.append(1)
        return {name: values * (np.nan if len(calls) > 2 else 1.0) for name, values in real(self, samples).items()}

    monkeypatch.setattr(PointMassTask, "metrics", metrics)
    run_dir, code, err = start(tmp_path, capsys)
    assert code == 1 and "iteration 1 produced a non-finite 'final_distance'" in err, err
    assert "1 completed iteration(s) are kept" in err
    assert [r["iteration"] for r in read_metrics(run_dir)] == [0] and not temporaries(run_dir)


def test_deferred_interrupts_hold_a_signal_until_the_block_ends():
    import signal
    import threading
    import time

    from gps.errors import deferred_interrupts

    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    worker = threading.Thread(target=time.sleep, args=(1.0,))  # like torch's threads: it may get the signal
    worker.start()
    try:
        for deliver in (lambda: signal.raise_signal(signal.SIGINT),
                        lambda: signal.pthread_kill(worker.ident, signal.SIGINT)):
            finished_block = False
            with pytest.raises(KeyboardInterrupt):
                with deferred_interrupts():
                    deliver()  # as if during an extension module's initialisation
                    time.sleep(0.05)
                    finished_block = True
            assert finished_block
    finally:
        signal.signal(signal.SIGINT, previous)
        worker.join()


# One writer per run folder.


def hold_lock_in_another_process(run_dir: Path):
    """A process holding ``run_dir``'s lock (as a run still training does), returned once it holds it."""
    import subprocess
    import sys

    code = ("import sys, time; from gps.run_lock import run_folder_lock\n"
            "with run_folder_lock(sys.argv[1]):\n    print('held', flush=True); time.sleep(600)\n")
    holder = subprocess.Popen([sys.executable, "-c", code, str(run_dir)], stdout=subprocess.PIPE, text=True,
                              cwd=Path(__file__).resolve().parents[1])
    assert holder.stdout.readline().strip() == "held"
    return holder


def test_a_second_writer_of_a_run_folder_exits_2_and_changes_nothing(finished_run, tmp_path, capsys):
    run_dir = copy_run(finished_run, tmp_path / "run")
    before = tree_digest(run_dir)
    holder = hold_lock_in_another_process(run_dir)
    try:
        code, err = run_cli(["resume", str(run_dir), "--iterations", "4"], capsys)
        assert code == 2 and "in use by another gps process" in err and len(err.splitlines()) == 1
        assert tree_digest(run_dir) == before
        empty = tmp_path / "empty"  # a run starting in a folder another process has just created and holds
        empty.mkdir()
        blocked = hold_lock_in_another_process(empty)
        try:
            code, err = run_cli(["run", str(write_experiment(tmp_path / "exp")), "--out", str(empty)], capsys)
            assert code == 2 and "in use by another gps process" in err
            assert empty.is_dir() and not any(empty.iterdir())
        finally:
            blocked.kill()
            blocked.wait()
    finally:
        holder.kill()  # SIGKILL: the kernel drops the lock with the process
        holder.wait()
    code, err = run_cli(["--quiet", "resume", str(run_dir), "--iterations", "4"], capsys)
    assert code == 0, err
    assert [r["iteration"] for r in read_metrics(run_dir)] == [0, 1, 2, 3]


def test_resume_iterations_becomes_the_runs_target(finished_run, tmp_path, capsys):
    """After 'resume --iterations 4', a plain resume aims at 4, not the 3 the run was started with."""
    run_dir = copy_run(finished_run, tmp_path / "run")
    assert main(["--quiet", "resume", str(run_dir), "--iterations", "4"]) == 0
    assert json.loads((run_dir / "config.json").read_text())["iterations"] == 4
    capsys.readouterr()
    assert main(["resume", str(run_dir)]) == 0
    out = " ".join(capsys.readouterr().out.split())  # the display wraps long lines
    assert "already has 4 iterations, its target of 4" in out and "--iterations N" in out


def test_version(capsys):
    import gps

    with pytest.raises(SystemExit) as exit_info:
        main(["--version"])
    assert exit_info.value.code == 0 and capsys.readouterr().out.strip() == f"gps {gps.__version__}"


def test_a_shipped_experiment_is_found_by_its_name(tmp_path, capsys, monkeypatch):
    from gps.experiment import SHIPPED_EXPERIMENTS, resolve_experiment_dir

    monkeypatch.chdir(tmp_path)  # no folder called arm_reach here
    assert resolve_experiment_dir(Path("arm_reach")) == SHIPPED_EXPERIMENTS / "arm_reach"
    (tmp_path / "arm_reach").mkdir()  # a folder of that name here comes first
    assert resolve_experiment_dir(Path("arm_reach")) == Path("arm_reach")
    code, err = run_cli(["run", "no_such_experiment", "--out", str(tmp_path / "out")], capsys)
    assert code == 2 and "neither a folder nor a shipped experiment" in err and "arm_reach_mdgps" in err
    assert not (tmp_path / "out").exists()
    (tmp_path / "arm_reach").rmdir()
    code, err = run_cli(["--quiet", "run", "arm_reach", "--out", str(tmp_path / "out"), "--iterations", "1",
                         "--set", "task.samples_per_condition=2"], capsys)
    assert code == 0, err
    assert json.loads((tmp_path / "out" / "config.json").read_text())["experiment"] == str(
        SHIPPED_EXPERIMENTS / "arm_reach")


def test_progress_csv_flattens_every_iteration(finished_run):
    import csv

    from gps.progress_table import flat_metrics

    rows = list(csv.DictReader((finished_run / "progress.csv").read_text().splitlines()))
    records = read_metrics(finished_run)
    assert [int(row["iteration"]) for row in rows] == [0, 1, 2]
    assert list(rows[0])[:3] == ["iteration", "episodes_total", "env_steps_total"]
    for row, record in zip(rows, records):
        assert float(row["cost/mean"]) == pytest.approx(np.mean(record["cost"]), rel=1e-12)
        assert float(row["cost/max"]) == max(record["cost"]) and float(row["kl/min"]) == min(record["kl"])
        assert float(row["seconds/total"]) == record["seconds"]["total"]
        assert set(row) == set(flat_metrics(records[-1])) | set(flat_metrics(record))


def test_flat_metrics_of_lists_with_gaps_booleans_and_warnings():
    from gps.progress_table import flat_metrics, progress_csv

    flat = flat_metrics({"iteration": 4, "model_spread": [None, 2.0, 4.0], "step_rejected": [True, False],
                         "warnings": ["a", "b"], "seconds": {"total": 1.5}, "note": "text"})
    assert flat == {"iteration": 4.0, "model_spread/mean": 3.0, "model_spread/min": 2.0, "model_spread/max": 4.0,
                    "step_rejected/mean": 0.5, "step_rejected/min": 0.0, "step_rejected/max": 1.0,
                    "warnings": 2.0, "seconds/total": 1.5}
    text = progress_csv([{"iteration": 0, "eta": [1.0]}, {"iteration": 1, "eta": [2.0], "warnings": ["w"]}])
    assert text.splitlines() == ["iteration,eta/max,eta/mean,eta/min,warnings", "0,1,1,1,", "1,2,2,2,1"]


def test_tensorboard_event_files_hold_every_progress_column(tmp_path, capsys):
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run_dir, code, err = start(tmp_path, capsys, "--iterations", "2", "--tensorboard")
    assert code == 0, err
    assert json.loads((run_dir / "config.json").read_text())["tensorboard"] is True
    assert main(["--quiet", "resume", str(run_dir), "--iterations", "3"]) == 0  # a resume logs on
    records = read_metrics(run_dir)
    events = EventAccumulator(str(run_dir / "tensorboard"))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    assert {"cost/mean", "cost/min", "cost/max", "final_distance/max", "eta/mean", "seconds/total"} <= tags
    for tag, key, reduce in (("cost/mean", "cost", np.mean), ("final_distance/max", "final_distance", np.max)):
        scalars = events.Scalars(tag)
        assert [s.step for s in scalars] == [0, 1, 2]
        np.testing.assert_allclose([s.value for s in scalars], [reduce(r[key]) for r in records], rtol=1e-6)


def test_tensorboard_without_its_package_is_refused_before_anything_is_written(tmp_path, capsys, monkeypatch):
    import builtins

    real_import = builtins.__import__

    def without_tensorboard(name, *args, **kwargs):
        if name == "tensorboard" or name.startswith("tensorboard."):
            raise ImportError(f"No module named {name!r}")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", without_tensorboard)
    run_dir, code, err = start(tmp_path, capsys, "--iterations", "1", "--tensorboard")
    assert code == 2 and "needs the tensorboard package" in err and len(err.splitlines()) == 1
    assert not run_dir.exists()


def test_wandb_logs_every_progress_column_offline(tmp_path, capsys, monkeypatch):
    pytest.importorskip("wandb", reason="the wandb extra is not installed")
    monkeypatch.delenv("WANDB_MODE", raising=False)  # the default: offline, no network, no account
    run_dir, code, err = start(tmp_path, capsys, "--iterations", "2", "--wandb")
    assert code == 0, err
    assert json.loads((run_dir / "config.json").read_text())["wandb"] is True
    (offline,) = (run_dir / "wandb").glob("offline-run-*/run-*.wandb")
    history = wandb_history(offline)
    records = read_metrics(run_dir)
    assert [row["_step"] for row in history] == [0, 1]
    for row, record in zip(history, records):
        assert row["cost/mean"] == pytest.approx(np.mean(record["cost"]), rel=1e-12)
        assert row["final_distance/max"] == pytest.approx(np.max(record["final_distance"]), rel=1e-12)
        assert "seconds/total" in row


def wandb_history(path: Path) -> list[dict]:
    """The logged rows of an offline W&B run file: its records (protobuf ``Record``s in the LevelDB log
    format: 32 KiB blocks, each record a 7-byte header of CRC, length and kind) that are history."""
    from wandb.proto import wandb_internal_pb2

    data, block, position, pending, rows = path.read_bytes(), 32768, 7, b"", []
    assert data[:4] == b":W&B"
    while position + 7 <= len(data):
        left = block - position % block
        length, kind = int.from_bytes(data[position + 4:position + 6], "little"), data[position + 6]
        if left < 7 or (length == 0 and kind == 0):  # the rest of the block is padding
            position += left
            continue
        pending += data[position + 7:position + 7 + length]
        position += 7 + length
        if kind in (1, 4):  # a full record, or the last piece of one
            record = wandb_internal_pb2.Record()
            record.ParseFromString(pending)
            pending = b""
            if record.WhichOneof("record_type") == "history":
                rows.append({item.key or "/".join(item.nested_key): json.loads(item.value_json)
                             for item in record.history.item})
    return rows


def test_wandb_without_its_package_is_refused_before_anything_is_written(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "wandb", None)  # import wandb raises ImportError
    run_dir, code, err = start(tmp_path, capsys, "--iterations", "1", "--wandb")
    assert code == 2 and "needs the wandb package" in err and len(err.splitlines()) == 1
    assert not run_dir.exists()


def test_config_prints_every_key_with_its_type_and_value_as_set_takes_them(tmp_path, capsys):
    from gps.config import apply_override, parse_literal
    from gps.experiment import load_experiment

    exp = write_experiment(tmp_path / "exp")
    assert main(["config", str(exp), "--set", "task.samples_per_condition=7", "--seed", "4"]) == 0
    lines = capsys.readouterr().out.splitlines()
    import re

    rows = {match[1]: list(match.groups()) for match in (re.match(r"(\S+) {2,}(.+?) {2,}(.*)$", line) for line in lines)}
    assert rows["task.samples_per_condition"][1:] == ["int", "7"] and rows["seed"][1:] == ["int", "4"]
    assert rows["iterations"][2] == "3" and rows["algorithm_name"][2] == "'traj_opt'"
    config, _ = load_experiment(exp, ["task.samples_per_condition=7"], None, 4)
    for key, _, value in rows.values():  # each printed key and value goes back through --set unchanged
        if key not in ("task_name", "algorithm_name"):
            assert apply_override(config, key, parse_literal(value)) == config, key
