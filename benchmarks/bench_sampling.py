"""Sampling speed on arm_reach's first iteration: the per-rollout loop, batched stepping and Ray.

Samples iteration 0 of ``experiments/arm_reach`` (its initial controllers, 4 conditions × 5
rollouts × T=100, the run's own noise) with the per-rollout loop (``MujocoAgent.sample`` per
condition, the reference) and with ``mujoco.batch`` on 1 and 2 threads (``sample_many``), checks
that all give the same samples, and times MuJoCo alone replaying the same torques over the same
substeps (``mujoco.rollout``, one thread, open loop: the raw ``mj_step`` time of the same steps).
Every repeat runs every local mode once, interleaved, so that the load of a shared machine falls on
all of them alike; medians over the repeats. With Ray installed (and without ``--no-ray``), the Ray
backend with 1 and 2 workers on a loopback cluster follows, each in a block of repeats after one
warm-up call (which starts the workers); it is checked to give the same samples too. Prints rollouts per second, the speed-ups over the loop
(goal: 2 threads ≥ 1.7×) and sampling time / raw step time (goal ≤ 1.2), with the core count and
the load average.

Run:  .venv/bin/python benchmarks/bench_sampling.py [--repeats 9]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # run from a checkout without installing

import numpy as np  # noqa: E402

import mujoco  # noqa: E402
from mujoco import rollout  # noqa: E402

from gps.algorithms import build_algorithm  # noqa: E402
from gps.experiment import load_experiment  # noqa: E402
from gps.noise import make_noise  # noqa: E402
from gps.runner import iteration_rng  # noqa: E402
from gps.sampling import RaySampler, SamplingConfig  # noqa: E402
from gps.threads import single_threaded  # noqa: E402


def replay_seconds(agent, conditions: list[int], batches) -> float:
    """Seconds MuJoCo alone needs to replay every batch's torques U (N, T, dU) over the same substeps."""
    model = agent.physics.model.ptr
    data = mujoco.MjData(model)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    initial, controls = [], []
    for condition, batch in zip(conditions, batches):
        agent._reset(condition)  # the agent's own data, at the condition's initial state
        state0 = np.empty(mujoco.mj_stateSize(model, spec))
        mujoco.mj_getState(model, agent.physics.data.ptr, state0, spec)
        initial.append(np.tile(state0, (batch.N, 1)))
        controls.append(np.repeat(batch.U, agent.rollout.substeps, axis=1))  # (N, T*substeps, dU)
    initial, controls = np.concatenate(initial), np.concatenate(controls)
    start = time.perf_counter()
    rollout.rollout(model, data, initial, controls)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=9)
    parser.add_argument("--experiment", type=Path, default=ROOT / "experiments" / "arm_reach")
    parser.add_argument("--no-ray", action="store_true", help="skip the Ray backend")
    args = parser.parse_args()

    config, _ = load_experiment(args.experiment)
    task_config = config.task
    task = config.task.build()
    agent = task.agent
    algorithm = build_algorithm(config.algorithm_name, config.algorithm, task)
    policies = algorithm.sampling_policies(algorithm.initial_state())
    conditions = list(range(len(policies)))
    noises = [make_noise(iteration_rng(config.seed, 0, 0, m), task.samples_per_condition, agent.T, agent.dU,
                         task.noise_smoothing) for m in conditions]
    n_rollouts = sum(noise.shape[0] for noise in noises)
    n_steps = n_rollouts * agent.T * agent.rollout.substeps

    modes = {
        "per-rollout loop": lambda: [agent.sample(p, m, e) for p, m, e in zip(policies, conditions, noises)],
        "mujoco.batch, 1 thread": lambda: agent.sample_many(policies, conditions, noises, threads=1),
        "mujoco.batch, 2 threads": lambda: agent.sample_many(policies, conditions, noises, threads=2),
    }
    times: dict[str, list[float]] = {name: [] for name in modes}
    replay: list[float] = []
    loads = [os.getloadavg()[0]]
    with single_threaded():  # as the runner samples
        reference = modes["per-rollout loop"]()  # warm-up, and the reference samples
        for name, run in modes.items():
            same = all(np.array_equal(a.X, b.X) and np.array_equal(a.U, b.U) for a, b in zip(reference, run()))
            if not same:
                raise SystemExit(f"{name}: the samples differ from the per-rollout loop's")
        for _ in range(args.repeats):
            for name, run in modes.items():
                start = time.perf_counter()
                run()
                times[name].append(time.perf_counter() - start)
            replay.append(replay_seconds(agent, conditions, reference))
            loads.append(os.getloadavg()[0])
        if not args.no_ray:
            try:
                import ray  # noqa: F401
            except ModuleNotFoundError:
                print("Ray is not installed (pip install -e '.[ray]'): its rows are skipped")
            else:
                os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"  # a loopback cluster
                for workers in (1, 2):
                    name = f"ray, {workers} worker{'s' if workers > 1 else ''}"
                    with RaySampler(task_config, SamplingConfig(backend="ray", workers=workers)) as sampler:
                        batches = sampler.sample(policies, conditions, noises)  # warm-up
                        if not all(np.array_equal(a.X, b.X) and np.array_equal(a.U, b.U)
                                   for a, b in zip(reference, batches)):
                            raise SystemExit(f"{name}: the samples differ from the per-rollout loop's")
                        times[name] = []
                        for _ in range(args.repeats):
                            start = time.perf_counter()
                            sampler.sample(policies, conditions, noises)
                            times[name].append(time.perf_counter() - start)
                            loads.append(os.getloadavg()[0])

    medians = {name: statistics.median(values) for name, values in times.items()}
    raw = statistics.median(replay)
    loop = medians["per-rollout loop"]
    print(f"{args.experiment.name}, iteration 0: {len(conditions)} conditions × {task.samples_per_condition} rollouts × "
          f"T={agent.T} × {agent.rollout.substeps} substeps = {n_steps} physics steps; the samples of every mode "
          "are identical")
    print(f"machine: {os.cpu_count()} cores; 1-minute load average {min(loads):.2f}–{max(loads):.2f} during the "
          f"runs (other processes share the cores); medians of {args.repeats} interleaved repeats")
    print(f"{'mode':<26}{'seconds':>9}{'rollouts/s':>12}{'vs loop':>9}{'/ raw mj_step':>15}")
    for name, seconds in medians.items():
        print(f"{name:<26}{seconds:>9.3f}{n_rollouts / seconds:>12.1f}{loop / seconds:>8.2f}×{seconds / raw:>15.2f}")
    print(f"{'raw mj_step (replay)':<26}{raw:>9.3f}{n_rollouts / raw:>12.1f}{loop / raw:>8.2f}×{1.0:>15.2f}")
    print(f"goals: 2 threads ≥ 1.7× the loop (got {loop / medians['mujoco.batch, 2 threads']:.2f}×); "
          f"sampling ≤ 1.2× raw mj_step time (1 thread: {medians['mujoco.batch, 1 thread'] / raw:.2f}, "
          f"2 threads: {medians['mujoco.batch, 2 threads'] / raw:.2f})")


if __name__ == "__main__":
    main()
