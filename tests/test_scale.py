"""The 100-condition reach (hyperparams/arm_reach_mdgps_100.py) and what keeps many conditions cheap:
its held-out targets, a small version run end to end, the subsampled mixture fit, the progress table."""

from __future__ import annotations

import json

import numpy as np
import pytest

import hyperparams
from agents.panda.conditions import random_reach_conditions
from gps.cli import main
from gps.dynamics.mixture_prior import MixturePriorConfig, fit_normalised_mixture
from gps.plots import plot_curves, plot_task_paths
from gps.progress import ProgressDisplay
from gps.task import Metric


def targets(conditions) -> np.ndarray:
    return np.array([c.target for c in conditions])


def nearest(points: np.ndarray, others: np.ndarray) -> np.ndarray:
    """(len(points),) distance from each point to the nearest of ``others``."""
    return np.linalg.norm(points[:, None] - others[None], axis=-1).min(axis=1)


def test_the_100_condition_task_holds_120_conditions_held_out_ones_5_cm_from_training():
    from hyperparams import arm_reach_mdgps_100 as h

    train, test = h.task.agent.conditions, h.task.test_conditions
    assert (len(train), len(test)) == (100, 20)
    assert h.HELD_OUT_SPACING == 0.05 == h.task.success_distance  # a training reach cannot pass a held-out one
    assert nearest(targets(test), targets(train)).min() >= 0.05
    assert len({c.target for c in train + test}) == 120
    # Built once per process: building the task again reuses the same memoised conditions.
    again = h.reach_task(100, 20)
    assert again.agent.conditions is train and again.test_conditions is test


def test_held_out_targets_keep_their_distance_and_nothing_else_changes():
    train = random_reach_conditions(6, 7)
    apart = random_reach_conditions(10, 1234, min_separation=0.1, exclude=train)
    assert nearest(targets(apart), targets(train)).min() >= 0.1
    assert random_reach_conditions(10, 1234, min_separation=0.0, exclude=train) == random_reach_conditions(10, 1234)
    # Without anything to keep away from, the spacing does not matter.
    assert random_reach_conditions(5, 1234, min_separation=0.3) == random_reach_conditions(5, 1234)
    with pytest.raises(ValueError, match="min_separation"):
        random_reach_conditions(3, 1234, min_separation=-0.1)
    with pytest.raises(ValueError, match="min_separation"):
        random_reach_conditions(3, 1234, min_separation=5.0, exclude=train)  # no target is 5 m from all


SMALL = """
from hyperparams.arm_reach_mdgps_100 import algorithms, reach_task

task = reach_task(3, 2)
"""


def test_a_small_version_runs_an_iteration_and_evaluates_on_held_out_targets(tmp_path, monkeypatch):
    package = tmp_path / "extra_hyperparams"
    package.mkdir()
    (package / "arm_reach_mdgps_small_test.py").write_text(SMALL)
    monkeypatch.setattr(hyperparams, "__path__", [*hyperparams.__path__, str(package)])
    exp = tmp_path / "exp"
    exp.mkdir()
    (exp / "experiment.toml").write_text('task = "arm_reach_mdgps_small_test"\nalgorithm = "mdgps"\niterations = 1\n')
    run = tmp_path / "run"
    sets = ["task.agent.T=20", "task.samples_per_condition=2", "algorithm.policy.sstep.iterations=20"]
    assert main(["--quiet", "run", str(exp), "--out", str(run), *[a for s in sets for a in ("--set", s)]]) == 0
    (record,) = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert len(record["cost"]) == len(record["policy_final_distance"]) == 3
    assert {"sampling", "dynamics", "cost", "policy_fit", "cstep", "sstep", "policy_eval", "checkpoint",
            "total"} <= set(record["seconds"])
    phases = sum(v for k, v in record["seconds"].items() if k != "total")
    assert phases <= record["seconds"]["total"]
    assert main(["--quiet", "eval", str(run), "--conditions", "test"]) == 0
    evaluation = json.loads((run / "eval.json").read_text())
    assert evaluation["conditions"] == "test" and len(evaluation["per_condition"]) == 2


def two_clusters(count: int) -> np.ndarray:
    """``count`` points, half near (−5, 0) and half near (5, 0), unit spread."""
    rng = np.random.default_rng(0)
    centres = np.where(np.arange(count)[:, None] % 2 == 0, [-5.0, 0.0], [5.0, 0.0])
    return centres + rng.normal(size=(count, 2))


def test_a_mixture_fitted_on_a_subset_of_the_points():
    points = two_clusters(20000)
    config = MixturePriorConfig(max_clusters=2, min_points_per_cluster=10)
    subset = MixturePriorConfig(max_clusters=2, min_points_per_cluster=10, max_points=1000)
    fitted = fit_normalised_mixture(points, 3, None, subset)
    assert fitted.n_points == 1000
    means = np.sort((fitted.mixture.means * fitted.std + fitted.mean)[:, 0])
    np.testing.assert_allclose(means, [-5.0, 5.0], atol=0.15)  # the clusters, from 5 % of the points
    again = fit_normalised_mixture(points, 3, None, subset)
    np.testing.assert_array_equal(again.mixture.means, fitted.mixture.means)  # the seed picks the subset
    other = fit_normalised_mixture(points, 4, None, subset)
    assert not np.array_equal(other.mean, fitted.mean)
    # As many points as allowed, or more allowed: the fit on all of them, bit for bit.
    whole = fit_normalised_mixture(points[:1000], 3, None, config)
    capped = fit_normalised_mixture(points[:1000], 3, None, subset)
    np.testing.assert_array_equal(capped.mixture.covariances, whole.mixture.covariances)
    assert capped.n_points == whole.n_points == 1000
    with pytest.raises(ValueError, match="max_points"):
        MixturePriorConfig(max_points=0)


def scaled_record(M: int) -> dict:
    ramp = np.linspace(0.0, 1.0, M)
    return {"iteration": 2, "episodes_total": 5 * M, "seconds": {"total": 1.0}, "cost": (10 + ramp).tolist(),
            "final_distance": (0.01 + ramp / 10).tolist(), "success_rate": (ramp < 0.5).astype(float).tolist(),
            "kl": [9.0] * M, "kl_target": [10.0] * M, "eta": [0.5] * M, "step_mult": [1.0] * M}


def test_the_table_of_many_conditions_shows_the_costliest_and_the_spread(capsys):
    distance = Metric("final_distance", "final distance", "m", "dist")
    ProgressDisplay().iteration(scaled_record(40), (distance,))
    rows = {line.split()[0]: line.split("│") for line in capsys.readouterr().out.splitlines() if "│" in line}
    assert set(rows) == {"39", "38", "37", "36", "35", "mean", "min", "max"}  # the 5 costliest, then the spread
    assert rows["39"][1].strip() == "11.00" and rows["min"][1].strip() == "10.00"
    assert rows["mean"][3].strip() == "50 %"  # 20 of 40 conditions succeed
    ProgressDisplay().iteration(scaled_record(20), (distance,))
    rows = [line.split()[0] for line in capsys.readouterr().out.splitlines() if "│" in line]
    assert rows == [str(m) for m in range(20)]


def test_plots_of_many_conditions(tmp_path):
    record = scaled_record(40)
    plot_curves([record, {**record, "iteration": 3}], tmp_path, (Metric("final_distance", "final distance", "m",
                                                                        "dist", threshold=0.05),))
    paths = [np.full((2, 5, 3), m / 40) + np.linspace(0, 0.1, 5)[:, None] for m in range(40)]
    plot_task_paths(paths, [p[0, -1] for p in paths], tmp_path, 3, "end-effector")
    assert {p.name for p in tmp_path.iterdir()} == {"cost.png", "success_rate.png", "final_distance.png", "paths.png"}
