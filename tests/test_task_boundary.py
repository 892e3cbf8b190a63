"""The task-neutral boundary: success and metrics of a task, per condition, per policy, in ``gps eval``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from agents.linear_system import PointMassConfig, PointMassTaskConfig
from gps.cli import main
from gps.samples import SampleBatch
from gps.task import PlotsPaths, RendersVideo, TimesRendering, condition_means, task_figures
from tests.run_records import experiment_folder, run_experiment


def batch_ending_at(task, positions) -> SampleBatch:
    """A point-mass batch of T=2 steps whose samples end at ``positions`` (N, 2), metres."""
    positions = np.asarray(positions, dtype=float)
    X = np.zeros((len(positions), 2, 4))
    X[:, -1, :2] = positions
    U = np.zeros((len(positions), 2, 2))
    return SampleBatch(X=X, U=U, noise=U.copy(), layout=task.layout)


@pytest.fixture(scope="module")
def task():
    return PointMassTaskConfig(system=PointMassConfig(T=2), success_distance=0.1).build()


def test_condition_means_average_the_metrics_and_count_the_successes(task):
    near_and_far = batch_ending_at(task, [[0.03, 0.04], [0.3, 0.4], [0.0, 0.09]])  # 0.05, 0.5, 0.09 m
    all_far = batch_ending_at(task, [[1.0, 0.0]])
    record = condition_means(task, [near_and_far, all_far])
    assert list(record) == ["final_distance", "success_rate"]
    np.testing.assert_allclose(record["final_distance"], [(0.05 + 0.5 + 0.09) / 3, 1.0])
    assert record["success_rate"] == [2 / 3, 0.0]
    policy = condition_means(task, [all_far], prefix="policy_")
    assert policy == {"policy_final_distance": [1.0], "policy_success_rate": [0.0]}


def test_task_figures_refuse_what_the_task_does_not_declare(task, monkeypatch):
    batch = batch_ending_at(task, [[0.0, 0.0], [1.0, 1.0]])
    metrics, success = task_figures(task, batch)
    assert success.tolist() == [True, False] and metrics["final_distance"].shape == (2,)
    monkeypatch.setattr(type(task), "metrics", lambda self, samples: {"depth": np.zeros(samples.N)})
    with pytest.raises(ValueError, match=r"\['depth'\].*\['final_distance'\]"):
        task_figures(task, batch)
    monkeypatch.setattr(type(task), "metrics", lambda self, samples: {"final_distance": np.zeros(3)})
    with pytest.raises(ValueError, match="shape"):
        task_figures(task, batch)
    monkeypatch.undo()
    monkeypatch.setattr(type(task), "success", lambda self, samples: np.zeros(samples.N))
    with pytest.raises(ValueError, match="bool"):
        task_figures(task, batch)


def test_capabilities_are_declared_not_probed(task):
    assert isinstance(task, PlotsPaths) and not isinstance(task, RendersVideo)
    assert not isinstance(task.agent, TimesRendering) and task.image_shape is None


def test_policy_figures_and_eval_come_from_the_task(tmp_path):
    """MDGPS on the point mass: ``policy_<metric>`` and ``policy_success_rate`` each iteration, and
    ``gps eval`` summarises the task's metrics and success per condition."""
    exp = experiment_folder(tmp_path, "point_mass", "mdgps", 2, {"algorithm.policy.sstep.iterations": 50})
    run_dir = tmp_path / "run"
    records = run_experiment(exp, run_dir)
    for record in records:
        # One noiseless rollout per condition: it succeeds or not, by the point mass's 5 cm test.
        assert record["policy_success_rate"] == [float(d < 0.05) for d in record["policy_final_distance"]]
        assert len(record["policy_cost"]) == len(record["success_rate"]) == 2
    assert main(["--quiet", "eval", str(run_dir), "--conditions", "train", "--episodes", "3"]) == 0
    evaluation = json.loads((Path(run_dir) / "eval.json").read_text())
    assert evaluation["success_distance"] == 0.05
    assert [metric["name"] for metric in evaluation["metrics"]] == ["final_distance"]
    for summary in evaluation["per_condition"]:
        assert summary["episodes"] == 3
        assert summary["max_final_distance"] >= summary["mean_final_distance"]
        assert summary["success_rate"] in (0.0, 1 / 3, 2 / 3, 1.0)
        if summary["max_final_distance"] < 0.05:
            assert summary["success_rate"] == 1.0
        if summary["mean_final_distance"] >= 0.05 * 3:  # then at least one episode ended beyond 5 cm
            assert summary["success_rate"] < 1.0


def test_policy_observes_the_whole_state_unless_told_which_slices():
    from gps.algorithms.global_policy import GlobalPolicyConfig, observed_indices
    from gps.samples import StateLayout

    layout = StateLayout((("joint_pos", 2), ("joint_vel", 2), ("ee_points", 3)))
    assert GlobalPolicyConfig().observed_state is None
    assert observed_indices(layout, None).tolist() == list(range(7))
    assert observed_indices(layout, ("ee_points", "joint_pos")).tolist() == [4, 5, 6, 0, 1]
    with pytest.raises(ValueError, match="observed_state"):
        observed_indices(layout, ("target",))
    with pytest.raises(ValueError, match="at least one"):
        GlobalPolicyConfig(observed_state=())
