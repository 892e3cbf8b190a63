"""MDGPS end to end on the point mass, policy linearisation, and ``gps eval`` / ``gps export``."""

from __future__ import annotations

import json
import shutil
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch
import warnings

import hyperparams
from gps.algorithms.mdgps import MDGPSConfig
from gps.cli import main
from gps.policy_opt.linearization import PolicyLinearizationConfig, fit_policy_prior, linearize_policy

HYPERPARAMS = textwrap.dedent("""
    from agents.linear_system import PointMassConfig, PointMassTaskConfig
    from gps.algorithms.global_policy import GlobalPolicyConfig
    from gps.algorithms.initial import InitialControllerConfig
    from gps.algorithms.local_controllers import LocalControllerConfig
    from gps.algorithms.mdgps import MDGPSConfig
    from gps.algorithms.traj_opt import TrajOptConfig
    from gps.dynamics.prior import DynamicsPriorConfig
    from gps.policy_opt.networks import NetworkConfig
    from gps.policy_opt.trainer import SStepConfig
    from gps.traj_opt.step_size import StepSizeConfig

    task = PointMassTaskConfig(system=PointMassConfig(T=30, initial_positions=((0.5, -0.3), (-0.4, 0.6), (0.3, 0.5))))
    _dynamics = DynamicsPriorConfig(max_clusters=4)
    algorithms = {
        "mdgps": MDGPSConfig(
            local=LocalControllerConfig(dynamics=_dynamics, step_size=StepSizeConfig(base_kl_step=2.0),
                                        initial_controller=InitialControllerConfig(noise_fraction=0.1)),
            policy=GlobalPolicyConfig(network=NetworkConfig(kind="mlp", hidden=(32, 32)),
                                      observed_state=("joint_pos", "joint_vel"),
                                      sstep=SStepConfig(iterations=300, batch_size=64, learning_rate=3e-3,
                                                        num_threads=1)),
        ),
        "traj_opt": TrajOptConfig(local=LocalControllerConfig(dynamics=_dynamics)),
    }
""")


@pytest.fixture(scope="module")
def experiment(tmp_path_factory):
    root = tmp_path_factory.mktemp("mdgps")
    package = root / "extra_hyperparams"
    package.mkdir()
    (package / "point_mass_mdgps_test.py").write_text(HYPERPARAMS)
    original = list(hyperparams.__path__)
    hyperparams.__path__.append(str(package))
    exp = root / "exp"
    exp.mkdir()
    (exp / "experiment.toml").write_text('task = "point_mass_mdgps_test"\nalgorithm = "mdgps"\niterations = 4\n')
    yield root, exp
    hyperparams.__path__[:] = original


# Seed 2. On this low-exploration point mass (initial noise 0.1 of the action scale) the first S-step
# sees samples too alike to pin down the controllers' feedback, and on some seeds (1 and 9 of 1–10
# since the noise is standard normal at every step, 6 before) its policy diverges in closed loop and
# drags the C-step after it: a known weakness of MDGPS here, not what these tests pin.
SEED = "2"


@pytest.fixture(scope="module")
def finished_run(experiment) -> Path:
    root, exp = experiment
    run_dir = root / "run"
    assert main(["--quiet", "run", str(exp), "--out", str(run_dir), "--seed", SEED]) == 0
    return run_dir


def read_metrics(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


def without_seconds(records):
    return [{k: v for k, v in r.items() if k != "seconds"} for r in records]


def test_mdgps_metrics_and_learning(finished_run):
    records = read_metrics(finished_run)
    assert len(records) == 4
    for record in records:
        assert {"policy_final_distance", "policy_cost", "policy_loss", "kl_policy"} <= set(record)
        assert {"sampling", "dynamics", "cstep", "sstep", "policy_eval", "total"} <= set(record["seconds"])
        assert len(record["policy_final_distance"]) == 3
        assert np.isfinite(record["policy_loss"])
    first, last = records[0], records[-1]
    assert max(last["final_distance"]) < 0.5 * min(first["final_distance"])
    assert np.mean(last["policy_final_distance"]) < 0.5 * np.mean([0.5831, 0.7211, 0.5831])  # the start distances
    assert len(set(last["step_mult"])) == 1  # one shared step multiplier
    assert last["step_mult"][0] != first["step_mult"][0]  # adapted, not frozen


def test_per_condition_step_rule_adapts_each_condition(experiment):
    root, exp = experiment
    run_dir = root / "per_condition"
    assert main(["--quiet", "run", str(exp), "--out", str(run_dir), "--seed", SEED, "--iterations", "2",
                 "--set", 'algorithm.step_rule="per_condition"']) == 0
    first, last = read_metrics(run_dir)
    assert len(set(first["step_mult"])) == 1 and len(set(last["step_mult"])) == 3


def test_unknown_step_rule_is_refused():
    with pytest.raises(ValueError, match="step_rule"):
        MDGPSConfig(step_rule="global")


def test_mdgps_resume_matches_uninterrupted(experiment, finished_run):
    root, exp = experiment
    run_dir = root / "resumed"
    assert main(["--quiet", "run", str(exp), "--out", str(run_dir), "--seed", SEED, "--iterations", "2"]) == 0
    assert main(["--quiet", "resume", str(run_dir), "--iterations", "4"]) == 0
    assert without_seconds(read_metrics(run_dir)) == without_seconds(read_metrics(finished_run))


def test_eval_writes_success_rates(finished_run):
    assert main(["--quiet", "eval", str(finished_run), "--conditions", "train", "--episodes", "2"]) == 0
    record = json.loads((finished_run / "eval.json").read_text())
    assert len(record["per_condition"]) == 3 and record["overall"]["episodes"] == 6
    for summary in record["per_condition"] + [record["overall"]]:
        assert {"success_rate", "mean_final_distance", "max_final_distance", "mean_cost"} <= set(summary)
        assert 0.0 <= summary["success_rate"] <= 1.0
        assert summary["max_final_distance"] >= summary["mean_final_distance"]


def test_export_runs_with_torch_alone(finished_run, tmp_path):
    out = tmp_path / "policy.pt"
    assert main(["--quiet", "export", str(finished_run), "--out", str(out)]) == 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # torch.jit is deprecated in favour of torch.export
        scripted = torch.jit.load(str(out))
    obs = torch.tensor([[0.3, -0.2, 0.0, 0.1]], dtype=torch.float32)
    action = scripted(obs)
    assert action.shape == (1, 2) and torch.isfinite(action).all()


def traj_opt_run(tmp_path: Path, iterations: int) -> Path:
    """A finished traj_opt run of the point-mass test task (the ``experiment`` fixture registers it)."""
    traj_exp = tmp_path / "traj"
    traj_exp.mkdir()
    (traj_exp / "experiment.toml").write_text(
        f'task = "point_mass_mdgps_test"\nalgorithm = "traj_opt"\niterations = {iterations}\n')
    run_dir = tmp_path / "traj_run"
    assert main(["--quiet", "run", str(traj_exp), "--out", str(run_dir)]) == 0
    return run_dir


def test_eval_of_a_traj_opt_run_rolls_out_its_local_controllers(experiment, tmp_path, capsys):
    from gps.evaluation import local_controllers, load_run

    run_dir = traj_opt_run(tmp_path, iterations=3)
    assert main(["--quiet", "eval", str(run_dir), "--conditions", "train"]) == 0
    record = json.loads((run_dir / "eval.json").read_text())
    assert record["evaluated"] == "local_controllers" and record["overall"]["episodes"] == 3
    # Each condition's episode is its own controller's mean, rolled out from the condition's start.
    config, iteration = load_run(run_dir)
    task = config.task.build()
    for m, controller in enumerate(local_controllers(run_dir, config, iteration)):
        batch = task.agent.sample(controller, m, np.zeros((1, task.agent.T, task.agent.dU)))
        assert record["per_condition"][m]["mean_final_distance"] == pytest.approx(
            float(task.metrics(batch)["final_distance"][0]), rel=1e-12)
    assert main(["--quiet", "eval", str(run_dir), "--conditions", "train", "--episodes", "2"]) == 0
    assert json.loads((run_dir / "eval.json").read_text())["overall"]["episodes"] == 6
    capsys.readouterr()
    assert main(["eval", str(run_dir), "--conditions", "test"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--conditions train" in err and len(err.splitlines()) == 1


def test_eval_of_a_run_without_policy_defaults_to_its_training_conditions(experiment, tmp_path, capsys):
    run_dir = traj_opt_run(tmp_path, iterations=1)
    capsys.readouterr()
    assert main(["eval", str(run_dir), "--conditions", "all"]) == 2
    err = capsys.readouterr().err.strip()
    assert "trains no global policy" in err and len(err.splitlines()) == 1
    assert not (run_dir / "eval.json").exists()
    assert main(["--quiet", "eval", str(run_dir)]) == 0  # the only conditions its controllers serve
    record = json.loads((run_dir / "eval.json").read_text())
    assert record["conditions"] == "train" and record["evaluated"] == "local_controllers"


def test_eval_with_corrupt_or_mismatched_policy(finished_run, tmp_path, capsys):
    run_dir = tmp_path / "run"
    shutil.copytree(finished_run, run_dir)
    (run_dir / "eval.json").unlink(missing_ok=True)
    last = sorted((run_dir / "checkpoints").glob("iteration_*"))[-1]
    config = json.loads((run_dir / "config.json").read_text())
    config["algorithm"]["policy"]["network"]["hidden"] = [16]
    (run_dir / "config.json").write_text(json.dumps(config))
    assert main(["eval", str(run_dir)]) == 2
    assert "does not fit" in capsys.readouterr().err
    shutil.copy(finished_run / "config.json", run_dir / "config.json")
    (last / "policy.safetensors").write_bytes(b"garbage")
    assert main(["eval", str(run_dir)]) == 2
    err = capsys.readouterr().err.strip()
    assert "policy file" in err and len(err.splitlines()) == 1
    assert not (run_dir / "eval.json").exists()


def test_eval_video_needs_a_known_suffix(finished_run, capsys):
    assert main(["eval", str(finished_run), "--video", str(finished_run / "clip.avi")]) == 2
    assert ".mp4 or .gif" in capsys.readouterr().err


def test_linearisation_recovers_a_linear_policy():
    rng = np.random.default_rng(0)
    N, T, dX, dU = 6, 12, 4, 2
    A = rng.standard_normal((dU, dX))
    b = rng.standard_normal(dU)
    X = rng.standard_normal((N, T, dX))
    mean = X @ A.T + b
    config = PolicyLinearizationConfig(max_clusters=2, min_points_per_cluster=20, regularization=1e-9)
    prior = fit_policy_prior([X], [mean], seed=0, previous=None, config=config)
    policy_cov = np.linspace(0.1, 0.02, T)[:, None, None] * np.eye(dU)  # Σ_π,t per step
    linearized = linearize_policy(X, mean, policy_cov, prior, config)
    np.testing.assert_allclose(linearized.K, np.broadcast_to(A, (T, dU, dX)), atol=1e-4)
    np.testing.assert_allclose(linearized.k, np.broadcast_to(b, (T, dU)), atol=1e-4)
    np.testing.assert_allclose(linearized.cov, policy_cov, atol=1e-4)


def test_eval_out_writes_its_own_file_and_leaves_eval_json(finished_run, tmp_path):
    eval_json = finished_run / "eval.json"
    before = eval_json.read_bytes() if eval_json.exists() else None
    out = tmp_path / "evals" / "train.json"
    assert main(["--quiet", "eval", str(finished_run), "--conditions", "train", "--out", str(out)]) == 0
    record = json.loads(out.read_text())
    assert record["conditions"] == "train" and record["run"] == str(finished_run)
    assert (eval_json.read_bytes() if eval_json.exists() else None) == before


def test_paths_plot_gets_the_policy_rollouts_behind_its_metrics(experiment, monkeypatch):
    import gps.plots
    from gps.plots import DEFAULT_PATH_VIEWS, plot_task_paths

    root, exp = experiment
    calls = []

    def keep(*args, **kwargs):
        calls.append((args, kwargs))
        plot_task_paths(*args, **kwargs)

    monkeypatch.setattr(gps.plots, "plot_task_paths", keep)
    run_dir = root / "paths"
    assert main(["--quiet", "run", str(exp), "--out", str(run_dir), "--seed", SEED, "--iterations", "1"]) == 0
    (args, kwargs), = calls
    record, = read_metrics(run_dir)
    policy_paths = kwargs["policy_paths"]
    assert [p.shape for p in policy_paths] == [(1, 30, 3)] * 3  # one noiseless rollout per condition
    # The very rollouts of the policy's recorded figures, not the local controllers' samples.
    np.testing.assert_allclose([np.linalg.norm(p[0, -1]) for p in policy_paths], record["policy_final_distance"])
    assert not np.allclose([np.linalg.norm(p[:, -1], axis=-1).mean() for p in args[0]],
                           record["policy_final_distance"])
    assert kwargs["views"] == DEFAULT_PATH_VIEWS and kwargs["dt"] > 0
    assert (run_dir / "plots" / "paths.png").stat().st_size > 1000
