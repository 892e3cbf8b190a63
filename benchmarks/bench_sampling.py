"""Sampling overhead of the Panda reach agent versus bare MuJoCo stepping.

Prints raw ``mj_step`` throughput, the time to sample 4 conditions × 5 rollouts
× T=100 with a zero-mean linear-Gaussian controller, the time MuJoCo alone
takes to replay the same torques over the same substeps (``mujoco.rollout``,
one thread, open loop), and their ratio (goal ≤ 2.0). Medians over repeats.

Run:  .venv/bin/python benchmarks/bench_sampling.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing

import numpy as np  # noqa: E402

from agents.panda import PandaReachAgent, PandaReachConfig  # noqa: E402  (selects MUJOCO_GL first)
import mujoco  # noqa: E402
from mujoco import rollout  # noqa: E402

from gps.controllers import LinearGaussianController  # noqa: E402


def replay_seconds(agent: PandaReachAgent, condition: int, U: np.ndarray) -> float:
    """Seconds MuJoCo alone needs to replay torques U (N, T, dU) over the same substeps."""
    model = agent.physics.model.ptr
    data = mujoco.MjData(model)
    agent._reset(condition)  # the agent's own data, at the condition's initial state
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state0 = np.empty(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, agent.physics.data.ptr, state0, spec)
    controls = np.repeat(U, agent.config.substeps, axis=1)  # (N, T*substeps, dU)
    initial = np.tile(state0, (U.shape[0], 1))
    start = time.perf_counter()
    rollout.rollout(model, data, initial, controls)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--rollouts", type=int, default=5)
    parser.add_argument("--sigma", type=float, default=1.0, help="controller action std, N·m")
    args = parser.parse_args()

    agent = PandaReachAgent(PandaReachConfig(T=100))
    T, dU, dX = agent.T, agent.dU, agent.dX
    controller = LinearGaussianController.from_covariance(
        K=np.zeros((T, dU, dX)), k=np.zeros((T, dU)), cov=np.tile(np.eye(dU) * args.sigma**2, (T, 1, 1))
    )
    rng = np.random.default_rng(0)
    noises = [agent.make_noise(rng, args.rollouts) for _ in range(agent.n_conditions)]
    agent.raw_step_throughput(2000)  # warm up

    raw, sampling, replay = [], [], []
    for _ in range(args.repeats):
        raw.append(agent.raw_step_throughput(20000))
        start = time.perf_counter()
        batches = [agent.sample(controller, c, noises[c]) for c in range(agent.n_conditions)]
        sampling.append(time.perf_counter() - start)
        replay.append(sum(replay_seconds(agent, c, b.U) for c, b in enumerate(batches)))

    n_steps = agent.n_conditions * args.rollouts * T * agent.config.substeps
    raw_med, sample_med, replay_med = (statistics.median(v) for v in (raw, sampling, replay))
    print(f"physics steps per rollout set: {n_steps} ({agent.n_conditions} conditions × {args.rollouts} rollouts × "
          f"T={T} × {agent.config.substeps} substeps)")
    print(f"raw mj_step throughput:          {raw_med:,.0f} steps/s  (median of {args.repeats})")
    print(f"sampling time:                   {sample_med * 1e3:.1f} ms  ({n_steps / sample_med:,.0f} steps/s)")
    print(f"MuJoCo-only replay, same steps:  {replay_med * 1e3:.1f} ms")
    print(f"raw throughput time, same steps: {n_steps / raw_med * 1e3:.1f} ms")
    print(f"ratio sampling / replay:         {sample_med / replay_med:.2f}  (goal <= 2.0)")
    print(f"ratio sampling / raw-throughput: {sample_med * raw_med / n_steps:.2f}")


if __name__ == "__main__":
    main()
