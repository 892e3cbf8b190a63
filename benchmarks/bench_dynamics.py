"""Benchmark the dynamics phase of one iteration: GMM prior refit plus per-condition dynamics fits.

Workload: T=100, dX=32, dU=7, 4 conditions × 5 samples per iteration, a prior buffer of 20 trajectories.
Two layouts are timed: one prior shared by all conditions (updated once with the 20 new trajectories) and
one prior per condition (4 updates with 5 trajectories each). Medians over the warm-started iterations.

Run: .venv/bin/python benchmarks/bench_dynamics.py [--iterations 8]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from threadpoolctl import threadpool_limits

from gps.dynamics import DynamicsPrior, DynamicsPriorConfig, fit_dynamics

T, DX, DU, CONDITIONS, SAMPLES = 100, 32, 7, 4, 5


def make_system(rng: np.random.Generator):
    """A random-ish stable time-varying linear system with a mild nonlinearity, and a feedback controller."""
    base = rng.normal(size=(DX, DX)) / np.sqrt(DX)
    base *= 0.95 / np.max(np.abs(np.linalg.eigvals(base)))
    drift = rng.normal(size=(DX, DX)) / np.sqrt(DX) * 0.05
    phase = np.sin(np.linspace(0, np.pi, T - 1))[:, None, None]
    A = base[None] + phase * drift[None]
    B = rng.normal(size=(T - 1, DX, DU)) * 0.3
    c = rng.normal(size=(T - 1, DX)) * 0.05
    gains = rng.normal(size=(DU, DX)) * 0.05
    starts = rng.normal(size=(CONDITIONS, DX))
    return A, B, c, gains, starts


def rollout(system, rng: np.random.Generator, iteration: int):
    """Sample SAMPLES noisy trajectories from each condition; returns X (C, S, T, dX), U (C, S, T, dU)."""
    A, B, c, gains, starts = system
    X = np.zeros((CONDITIONS, SAMPLES, T, DX))
    U = rng.normal(size=(CONDITIONS, SAMPLES, T, DU)) * 0.5
    X[:, :, 0] = starts[:, None] + 0.05 * rng.normal(size=(CONDITIONS, SAMPLES, DX))
    bias = 0.1 * np.sin(iteration + np.arange(DU))  # the controller moves a little every iteration
    for t in range(T - 1):  # the simulator is sequential in time by nature
        U[:, :, t] += X[:, :, t] @ (-gains.T) + bias
        X[:, :, t + 1] = (X[:, :, t] @ A[t].T + U[:, :, t] @ B[t].T + c[t]
                          + 0.1 * np.tanh(X[:, :, t]) + 0.01 * rng.normal(size=(CONDITIONS, SAMPLES, DX)))
    return X, U


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--iterations", type=int, default=8)
    parser.add_argument("--warm-max-iterations", type=int, default=DynamicsPriorConfig.mixture_warm_max_iterations)
    parser.add_argument("--blas-threads", type=int, default=1,
                        help="BLAS threads; 1 is fastest on a busy 2-core machine (multi-threaded BLAS on "
                             "these small matrices spins when cores are shared)")
    args = parser.parse_args()
    with threadpool_limits(limits=args.blas_threads):
        run(args)


def run(args) -> None:
    rng = np.random.default_rng(0)
    system = make_system(rng)
    config = DynamicsPriorConfig(mixture_warm_max_iterations=args.warm_max_iterations)
    shared = DynamicsPrior(config)
    per_condition = [DynamicsPrior(config) for _ in range(CONDITIONS)]
    rows = []
    # Warm the buffers so that every timed iteration sees a full buffer (20 trajectories).
    for iteration in range(-4, args.iterations):
        X, U = rollout(system, rng, iteration)
        start = time.perf_counter()
        shared = shared.update(X.reshape(-1, T, DX), U.reshape(-1, T, DU), seed=iteration + 4)
        shared_update = time.perf_counter() - start
        start = time.perf_counter()
        dynamics = [fit_dynamics(X[m], U[m], shared, config.regularization) for m in range(CONDITIONS)]
        fits = time.perf_counter() - start
        start = time.perf_counter()
        per_condition = [prior.update(X[m], U[m], seed=iteration + 4) for m, prior in enumerate(per_condition)]
        per_condition_updates = time.perf_counter() - start
        A, B = system[0], system[1]
        error = max(np.abs(d.F[:-1, :, :DX] - A).max() for d in dynamics)
        if iteration >= 0:
            rows.append((shared_update, fits, per_condition_updates))
        print(f"iteration {iteration:3d}: shared update {shared_update * 1e3:7.1f} ms (K={shared.mixture.n_clusters}, "
              f"buffer {shared.X.shape[0]}), 4 fits {fits * 1e3:6.1f} ms, 4 per-condition updates "
              f"{per_condition_updates * 1e3:7.1f} ms, max |F_x - A| {error:.3f}", flush=True)
    shared_update, fits, per_condition_updates = np.median(np.array(rows), axis=0)
    print(f"BLAS threads {args.blas_threads}, warm EM iterations {args.warm_max_iterations}")
    print(f"median over {len(rows)} warm iterations (T={T}, dX={DX}, dU={DU}, {CONDITIONS}x{SAMPLES} samples):")
    print(f"  shared prior update (20 trajectories -> buffer 20)  {shared_update * 1e3:7.1f} ms")
    print(f"  4 x fit_dynamics                                     {fits * 1e3:7.1f} ms")
    print(f"  shared update + 4 fits                               {(shared_update + fits) * 1e3:7.1f} ms")
    print(f"  4 per-condition prior updates (5 trajectories each) {per_condition_updates * 1e3:7.1f} ms")
    print(f"  4 per-condition updates + 4 fits                     {(per_condition_updates + fits) * 1e3:7.1f} ms")


if __name__ == "__main__":
    main()
