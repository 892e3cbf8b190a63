"""BADMM: the augmented C-step cost, the dual pieces, a CLI run with exact resume, and learning on the point mass."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from gps.algorithms.badmm import (BADMM, BADMMConfig, action_mismatch, augmented_cost, covariance_kl, dual_step,
                                  dual_targets, policy_quadratic_cost, scheduled_policy_weight)
from gps.cli import main
from gps.controllers.linear_gaussian import LinearGaussianController
from gps.costs.base import QuadraticCost
from gps.samples import SampleBatch, StateLayout

BADMM_KEYS = {"kl", "kl_target", "eta", "step_mult", "cstep_backward_passes", "policy_loss", "kl_policy",
              "policy_weight", "policy_final_distance"}
SECONDS_KEYS = {"dynamics", "cost", "policy_fit", "cstep", "sstep"}

T, dX, dU = 5, 3, 2


def random_controller(rng: np.random.Generator) -> LinearGaussianController:
    A = rng.normal(size=(T, dU, dU))
    return LinearGaussianController.from_covariance(rng.normal(size=(T, dU, dX)), rng.normal(size=(T, dU)),
                                                    A @ np.swapaxes(A, -1, -2) + 0.5 * np.eye(dU))


def random_cost(rng: np.random.Generator) -> QuadraticCost:
    A = rng.normal(size=(T, dX + dU, dX + dU))
    return QuadraticCost(C=A @ np.swapaxes(A, -1, -2), c=rng.normal(size=(T, dX + dU)), const=rng.normal(size=T))


def evaluate(cost: QuadraticCost, z: np.ndarray) -> np.ndarray:
    """0.5 zᵀCz + cᵀz + const per step, z (T, dX+dU)."""
    return 0.5 * np.einsum("ti,tij,tj->t", z, cost.C, z) + np.einsum("ti,ti->t", cost.c, z) + cost.const


def test_augmented_cost_with_zero_weight_and_dual_is_the_task_cost():
    rng = np.random.default_rng(0)
    task_cost, policy = random_cost(rng), random_controller(rng)
    augmented = augmented_cost(task_cost, policy, 0.0, np.zeros((T, dU)))
    np.testing.assert_allclose(augmented.C, task_cost.C)
    np.testing.assert_allclose(augmented.c, task_cost.c)
    np.testing.assert_allclose(augmented.const, task_cost.const)


def test_dual_term_has_gradient_minus_lambda_in_u():
    rng = np.random.default_rng(1)
    task_cost, policy = random_cost(rng), random_controller(rng)
    dual = rng.normal(size=(T, dU))
    base = augmented_cost(task_cost, policy, 0.3, np.zeros((T, dU)))
    with_dual = augmented_cost(task_cost, policy, 0.3, dual)
    np.testing.assert_allclose(with_dual.C, base.C)
    np.testing.assert_allclose(with_dual.c[:, :dX], base.c[:, :dX])
    np.testing.assert_allclose(with_dual.c[:, dX:] - base.c[:, dX:], -dual)  # ∇_u (−λᵀu) = −λ


def test_policy_cost_is_the_gaussian_quadratic_form():
    rng = np.random.default_rng(2)
    policy = random_controller(rng)
    cost = policy_quadratic_cost(policy)
    x, u = rng.normal(size=(T, dX)), rng.normal(size=(T, dU))
    residual = u - np.einsum("tux,tx->tu", policy.K, x) - policy.k
    expected = 0.5 * np.einsum("ti,tij,tj->t", residual, policy.inv_cov, residual)
    np.testing.assert_allclose(evaluate(cost, np.concatenate([x, u], axis=-1)), expected, rtol=1e-10, atol=1e-10)


def test_dual_step_moves_lambda_along_the_precision_weighted_mismatch():
    rng = np.random.default_rng(3)
    controller = random_controller(rng)
    X = rng.normal(size=(4, T, dX))
    batch = SampleBatch(X=X, U=np.zeros((4, T, dU)), noise=np.zeros((4, T, dU)),
                        layout=StateLayout((("joint_pos", 2), ("joint_vel", 1))))
    controller_mean = np.einsum("tux,ntx->ntu", controller.K, X) + controller.k
    offset = rng.normal(size=(T, dU))
    policy_mean = (controller_mean + offset).reshape(-1, dU)
    mismatch = action_mismatch([batch], [controller], policy_mean)
    np.testing.assert_allclose(mismatch[0], offset, atol=1e-12)
    new = dual_step(np.zeros((1, T, dU)), np.array([0.5]), controller.inv_cov[None], mismatch, step=0.2)
    np.testing.assert_allclose(new[0], 0.1 * np.einsum("tuv,tv->tu", controller.inv_cov, offset))


def test_policy_weight_schedule_grows_above_and_shrinks_below_target_within_bounds():
    config = BADMMConfig(initial_policy_weight=0.01, policy_weight_growth=2.0, min_policy_weight=0.006,
                         max_policy_weight=0.015, kl_policy_target=1.0)
    weight = scheduled_policy_weight(np.full(3, 0.01), np.array([5.0, 0.1, 1.0]), config)
    np.testing.assert_allclose(weight, [0.015, 0.006, 0.006])


def test_policy_weight_schedule_keeps_weights_inside_the_dead_band():
    config = BADMMConfig(policy_weight_growth=2.0, kl_policy_target=1.0, kl_policy_band=2.0)
    weight = scheduled_policy_weight(np.full(5, 0.01), np.array([2.5, 1.9, 1.0, 0.6, 0.4]), config)
    np.testing.assert_allclose(weight, [0.02, 0.01, 0.01, 0.01, 0.005])


def test_covariance_kl_is_the_whole_kl_when_the_means_agree():
    from gps.traj_opt.batch import ControllerBatch
    from gps.traj_opt.forward import Marginals
    from gps.traj_opt.kl import trajectory_kl

    rng = np.random.default_rng(5)
    p, q = random_controller(rng), random_controller(rng)
    same_mean = LinearGaussianController.from_covariance(p.K, p.k, q.cov)
    A = rng.normal(size=(T, dX + dU, dX + dU))
    marginals = Marginals(mean=rng.normal(size=(1, T, dX + dU)), cov=(A @ np.swapaxes(A, -1, -2))[None], dX=dX)
    batch, reference = ControllerBatch.stack([p]), ControllerBatch.stack([same_mean])
    expected = trajectory_kl(marginals, batch, reference, per_step=True)
    np.testing.assert_allclose(covariance_kl(batch, reference), expected, rtol=1e-9, atol=1e-12)
    assert (covariance_kl(batch, ControllerBatch.stack([p])) < 1e-9).all()
    assert (trajectory_kl(marginals, batch, ControllerBatch.stack([q]), per_step=True)
            >= covariance_kl(batch, ControllerBatch.stack([q])) - 1e-9).all()


def test_policy_linearisation_matching_the_controller_has_no_covariance_kl():
    """A policy whose mean is the controller's and whose Σ_π,t comes from the controller's precisions at
    each step linearises to π̄ with Σ̄_t ≈ Σ_t, so the covariance part of KL(p ‖ π̄) vanishes at every
    step; a single stationary Σ_π (the former closed form) leaves a floor where Σ_t varies with t."""
    from gps.algorithms.global_policy import controller_targets, row_time_steps
    from gps.policy_opt.linearization import PolicyLinearizationConfig, fit_policy_prior, linearize_policy
    from gps.policy_opt.policy import covariance_from_precisions
    from gps.traj_opt.batch import ControllerBatch

    rng = np.random.default_rng(6)
    N = 60
    K, k = rng.normal(size=(dU, dX)), rng.normal(size=dU)
    scale = np.geomspace(1.0, 0.01, T)[:, None, None]  # wide early, narrow near the end, as on the reach
    A = rng.normal(size=(dU, dU))
    controller = LinearGaussianController.from_covariance(np.broadcast_to(K, (T, dU, dX)), np.broadcast_to(k, (T, dU)),
                                                          scale * (A @ A.T + 0.5 * np.eye(dU)))
    X = rng.normal(size=(N, T, dX))
    batch = SampleBatch(X=X, U=np.zeros((N, T, dU)), noise=np.zeros((N, T, dU)),
                        layout=StateLayout((("joint_pos", 2), ("joint_vel", 1))))
    mean, precision = controller_targets([batch], (controller,))
    policy_cov = covariance_from_precisions(precision, row_time_steps([batch]), T)
    np.testing.assert_allclose(policy_cov, controller.cov, rtol=1e-10)
    config = PolicyLinearizationConfig(max_clusters=2, min_points_per_cluster=20, regularization=1e-9)
    policy_mean = mean.reshape(N, T, dU)
    prior = fit_policy_prior([X], [policy_mean], seed=0, previous=None, config=config)
    linearization = linearize_policy(X, policy_mean, policy_cov, prior, config)
    kl = covariance_kl(ControllerBatch.stack([controller]), ControllerBatch.stack([linearization]))
    assert kl.shape == (1, T) and (kl < 1e-6).all()
    stationary = np.broadcast_to(np.linalg.inv(precision.mean(axis=0)), (T, dU, dU))
    floor = covariance_kl(ControllerBatch.stack([controller]),
                          ControllerBatch.stack([linearize_policy(X, policy_mean, stationary, prior, config)]))
    assert floor.mean() > 0.5


def test_dual_targets_clip_row_weights_at_a_multiple_of_the_median_but_shift_with_the_true_weight():
    rng = np.random.default_rng(4)
    layout = StateLayout((("joint_pos", 2), ("joint_vel", 1)))
    controllers = [random_controller(rng) for _ in range(4)]
    batches = [SampleBatch(X=rng.normal(size=(2, T, dX)), U=np.zeros((2, T, dU)), noise=np.zeros((2, T, dU)),
                           layout=layout) for _ in range(4)]
    weight = np.array([1.0, 1.0, 4.0, 100.0])  # ν per condition; the rows' median is 2.5
    dual = rng.normal(size=(4, T, dU))
    mean, _, clipped = dual_targets(batches, controllers, dual, weight, max_weight_ratio=2.0)
    np.testing.assert_allclose(clipped.reshape(4, 2 * T), np.repeat([[0.4], [0.4], [1.6], [2.0]], 2 * T, axis=1))
    unclipped_mean, _, raw = dual_targets(batches, controllers, dual, weight)
    np.testing.assert_allclose(raw.reshape(4, 2 * T), np.repeat(weight[:, None], 2 * T, axis=1))
    np.testing.assert_allclose(mean, unclipped_mean)
    controller_mean = np.einsum("tux,ntx->ntu", controllers[3].K, batches[3].X) + controllers[3].k
    shift = np.einsum("tuv,tv->tu", controllers[3].cov, dual[3]) / 100.0
    np.testing.assert_allclose(mean[-2 * T:].reshape(2, T, dU), controller_mean - shift, rtol=1e-12)


@pytest.mark.parametrize("bad", [{"inner_iterations": 0}, {"policy_weight_growth": 1.0}, {"min_policy_weight": 0.0},
                                 {"initial_policy_weight": 1e4}, {"dual_step": -1.0}, {"kl_policy_target": 0.0},
                                 {"kl_policy_band": 0.5}, {"final_sstep_iterations": -1}, {"max_weight_ratio": 0.5}])
def test_config_rejects_bad_values(bad):
    with pytest.raises((ValueError, TypeError)):
        BADMMConfig(**bad)


def read_metrics(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


def write_experiment(folder: Path, iterations: int) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "experiment.toml").write_text(f'task = "point_mass"\nalgorithm = "badmm"\niterations = {iterations}\n')
    return folder


@pytest.fixture(scope="module")
def learning_run(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("badmm")
    run_dir = root / "run"
    assert main(["--quiet", "run", str(write_experiment(root / "exp", 6)), "--out", str(run_dir), "--seed", "0"]) == 0
    return run_dir


def test_cli_run_writes_the_badmm_metrics(learning_run):
    records = read_metrics(learning_run)
    assert [r["iteration"] for r in records] == list(range(6))
    for record in records:
        assert BADMM_KEYS <= set(record)
        assert SECONDS_KEYS <= set(record["seconds"])
        assert len(record["policy_weight"]) == len(record["kl_policy"]) == 2
    with np.load(learning_run / "checkpoints" / "iteration_0005" / "state.npz", allow_pickle=False) as arrays:
        assert arrays["dual"].shape == (2, 40, 2) and arrays["policy_weight"].shape == (2,)


def test_resume_matches_uninterrupted_run(tmp_path, learning_run):
    run_dir = tmp_path / "run"
    exp = write_experiment(tmp_path / "exp", 6)
    assert main(["--quiet", "run", str(exp), "--out", str(run_dir), "--seed", "0", "--iterations", "3"]) == 0
    assert main(["--quiet", "resume", str(run_dir), "--iterations", "6"]) == 0
    strip = lambda records: [{k: v for k, v in r.items() if k != "seconds"} for r in records]  # noqa: E731
    assert strip(read_metrics(run_dir)) == strip(read_metrics(learning_run))


def test_global_policy_learns_to_reach_on_the_point_mass(learning_run):
    records = read_metrics(learning_run)
    first, last = np.mean(records[0]["final_distance"]), np.mean(records[-1]["policy_final_distance"])
    assert last < 0.05 and last < 0.1 * first


def test_checkpoint_from_another_algorithm_is_refused(learning_run):
    from gps.errors import UserError
    from hyperparams import point_mass

    task = point_mass.task.build()
    algorithm = BADMM(point_mass.algorithms["badmm"], task)
    state = algorithm.load_checkpoint(learning_run / "checkpoints" / "iteration_0005")
    assert state.dual.shape == (2, 40, 2)
    from gps.algorithms.traj_opt import TrajOpt
    with pytest.raises(UserError, match="badmm"):
        TrajOpt(point_mass.algorithms["traj_opt"], task).load_checkpoint(learning_run / "checkpoints" / "iteration_0005")


def test_checkpoint_with_a_misshapen_or_non_positive_policy_weight_is_refused(tmp_path, learning_run):
    import shutil

    from gps.errors import UserError
    from hyperparams import point_mass

    folder = tmp_path / "iteration_0005"
    shutil.copytree(learning_run / "checkpoints" / "iteration_0005", folder)
    with np.load(folder / "state.npz", allow_pickle=False) as stored:
        arrays = dict(stored)
    algorithm = BADMM(point_mass.algorithms["badmm"], point_mass.task.build())
    for bad, message in ((np.broadcast_to(arrays["policy_weight"][:, None], (2, 40)).copy(), r"shape \(2, 40\)"),
                         (np.array([0.1, 0.0]), "entries ≤ 0")):
        np.savez(folder / "state.npz", **{**arrays, "policy_weight": bad})
        with pytest.raises(UserError, match=message):
            algorithm.load_checkpoint(folder)
