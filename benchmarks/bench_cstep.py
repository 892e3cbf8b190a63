"""Time the C-step (KL-constrained LQR) for M=4 conditions, T=100, dX=32, dU=7, on one BLAS thread.

Prints the median seconds per batched backward pass, per batched backward+forward+KL
pass, per full solve (cold start at η=1 and warm start from the previous η after the
step multiplier changed), and the passes per solve. On a real iteration's inputs:
benchmarks/bench_cstep_dynamics.py.

    .venv/bin/python benchmarks/bench_cstep.py
"""

from __future__ import annotations

import time

import numpy as np
from threadpoolctl import threadpool_limits

if __package__ in (None, ""):  # run as a script: make the repository root importable
    import pathlib, sys
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from gps.controllers.linear_gaussian import LinearGaussianController
from gps.costs.base import QuadraticCost
from gps.dynamics.linear_gaussian import LinearGaussianDynamics
from gps.traj_opt import ControllerBatch, CostBatch, DynamicsBatch, KLConstrainedLQR, forward_pass, trajectory_kl
from gps.traj_opt.lqr import deviation_backward, deviation_problem

T, DX, DU, M = 100, 32, 7, 4


def make_problem(rng: np.random.Generator):
    """Random stable time-varying dynamics, PD costs with a target, and a noisy previous controller."""
    dynamics, costs, references = [], [], []
    for _ in range(M):
        A0 = rng.normal(size=(DX, DX))
        A0 *= 0.98 / np.max(np.abs(np.linalg.eigvals(A0)))
        B0 = 0.1 * rng.normal(size=(DX, DU))
        drift = 0.01 * rng.normal(size=(T, DX, DX + DU))
        F = np.concatenate([A0, B0], axis=1)[None] + drift
        F[-1] = 0.0
        f = 0.01 * rng.normal(size=(T, DX))
        noise = np.broadcast_to(1e-3 * np.eye(DX), (T, DX, DX)).copy()
        dynamics.append(LinearGaussianDynamics(F=F, f=f, cov=noise, x0_mean=rng.normal(size=DX),
                                               x0_cov=1e-2 * np.eye(DX)))
        weights = np.r_[np.full(DX, 1.0), np.full(DU, 1e-2)]
        C = np.broadcast_to(np.diag(weights), (T, DX + DU, DX + DU)).copy()
        C[-1, :DX, :DX] *= 10.0
        target = np.r_[rng.normal(size=DX), np.zeros(DU)]
        c = -np.einsum("tij,j->ti", C, target)
        costs.append(QuadraticCost(C=C, c=c, const=np.zeros(T)))
        K = 0.1 * rng.normal(size=(T, DU, DX))
        k = 0.1 * rng.normal(size=(T, DU))
        references.append(LinearGaussianController.from_covariance(K, k, np.broadcast_to(0.5 * np.eye(DU), (T, DU, DU))))
    return dynamics, costs, references


def median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def main() -> None:
    rng = np.random.default_rng(0)
    dynamics, costs, references = make_problem(rng)
    solver = KLConstrainedLQR()
    kl_target = np.full(M, 0.2 * T)

    dyn_b, cost_b, ref_b = DynamicsBatch.stack(dynamics), CostBatch.stack(costs), ControllerBatch.stack(references)
    problem = deviation_problem(dyn_b, cost_b, ref_b)
    eta = np.ones(M)

    def backward():
        return deviation_backward(problem, eta, 0.0)

    def full_pass():
        result = backward()
        trajectory_kl(forward_pass(dyn_b, result.controller), result.controller, ref_b)

    backward()
    print(f"T={T} dX={DX} dU={DU} M={M} (batched)")
    print(f"backward pass (4 batched):         {median_time(backward, 30):.4f} s")
    print(f"backward+forward+KL pass (4 batched): {median_time(full_pass, 30):.4f} s")

    cold = solver.solve(dynamics, costs, references, kl_target, np.ones(M))
    print(f"cold solve (eta_init=1, target {kl_target[0]:g}): "
          f"{median_time(lambda: solver.solve(dynamics, costs, references, kl_target, np.ones(M)), 10):.4f} s, "
          f"batched passes {cold.batched_passes}, per-condition passes {cold.backward_passes.tolist()}, "
          f"eta {np.array2string(cold.eta, precision=3)}, kl/target {np.array2string(cold.kl / kl_target, precision=3)}")
    # A typical later iteration: the step multiplier changed by ~1.5x and η is warm-started.
    new_target = kl_target * np.array([1.5, 0.7, 1.3, 0.5])
    warm = solver.solve(dynamics, costs, references, new_target, cold.eta)
    t_warm = median_time(lambda: solver.solve(dynamics, costs, references, new_target, cold.eta), 10)
    print(f"warm solve (target x0.5-1.5, eta from cold): {t_warm:.4f} s, batched passes {warm.batched_passes}, "
          f"per-condition passes {warm.backward_passes.tolist()}, kl/target {np.array2string(warm.kl / new_target, precision=3)}")


if __name__ == "__main__":
    with threadpool_limits(limits=1):  # one thread is fastest for these small matrices on a shared machine
        main()
