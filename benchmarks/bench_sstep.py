"""Seconds per S-step: a state MLP and the visuomotor network, on the CPU.

State: 20 samples × 100 steps, dO = 14, dU = 7. Vision: 2000 images 3×64×64
(uint8) plus a 14-dim joint state. Each S-step runs ``--iterations`` gradient
steps (default: SStepConfig's 2000) with batch 64; the median of
``--repeats`` S-steps is reported, each from freshly initialised weights.
A full visuomotor S-step takes minutes on a CPU, so by default it is timed at
``--vision-iterations`` 100 steps and the time for ``--iterations`` projected
from the per-step cost (pass ``--vision-iterations 2000`` to time it whole).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np
import torch

from gps.policy_opt import GlobalPolicy, NetworkConfig, PolicyInputs, PolicyTrainer, SStepConfig

ACTION_DIM = 7
HORIZON = 100


def _targets(num: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Random target means (num, dU) and SPD precisions (num, dU, dU)."""
    factors = rng.normal(size=(num, ACTION_DIM, ACTION_DIM)) / np.sqrt(ACTION_DIM)
    return rng.normal(size=(num, ACTION_DIM)), factors @ np.swapaxes(factors, 1, 2) + np.eye(ACTION_DIM)


def _time_sstep(make_policy, inputs: PolicyInputs, config: SStepConfig, repeats: int, rng) -> list[float]:
    target_mean, target_precision = _targets(inputs.num, rng)
    seconds = []
    for repeat in range(repeats):
        policy = make_policy(repeat)
        started = time.perf_counter()
        PolicyTrainer(config).train(policy, inputs, target_mean, target_precision, np.arange(inputs.num) % HORIZON)
        seconds.append(time.perf_counter() - started)
    return seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=SStepConfig().iterations, help="gradient steps per S-step")
    parser.add_argument("--vision-iterations", type=int, default=100, help="gradient steps timed for the visuomotor S-step")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=None, help="SStepConfig.num_threads (default: torch's)")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    threads = args.threads or torch.get_num_threads()
    print(f"torch {torch.__version__}, {threads} intra-op threads, CPU ({os.cpu_count()} cores)")

    state_inputs = PolicyInputs(rng.normal(size=(20 * 100, 14)))
    state_config = SStepConfig(iterations=args.iterations, batch_size=64, num_threads=args.threads)
    seconds = _time_sstep(
        lambda seed: GlobalPolicy(NetworkConfig(kind="mlp"), 14, ACTION_DIM, HORIZON, seed=seed),
        state_inputs, state_config, args.repeats, rng,
    )
    median = statistics.median(seconds)
    print(f"state MLP (64, 64), 2000 rows × dO=14: {median:.3f} s per S-step "
          f"({args.iterations} steps, {1e3 * median / max(args.iterations, 1):.3f} ms/step), runs {[round(s, 3) for s in seconds]}")

    vision_iterations = args.vision_iterations
    image_shape = (3, 64, 64)
    vision_inputs = PolicyInputs(
        rng.normal(size=(2000, 14)), rng.integers(0, 256, size=(2000, *image_shape), dtype=np.uint8)
    )
    vision_config = SStepConfig(iterations=vision_iterations, batch_size=64, num_threads=args.threads)
    network = NetworkConfig(kind="visuomotor")
    seconds = _time_sstep(
        lambda seed: GlobalPolicy(network, 14, ACTION_DIM, HORIZON, image_shape=image_shape, seed=seed),
        vision_inputs, vision_config, args.repeats, rng,
    )
    median = statistics.median(seconds)
    print(f"visuomotor conv{network.conv_channels} k{network.kernel_size} s{network.first_stride} + spatial softmax, "
          f"2000 images 3×64×64: {median:.3f} s per S-step of {vision_iterations} steps "
          f"({1e3 * median / max(vision_iterations, 1):.2f} ms/step; projected "
          f"{median * args.iterations / max(vision_iterations, 1):.1f} s for {args.iterations} steps), "
          f"runs {[round(s, 3) for s in seconds]}")


if __name__ == "__main__":
    main()
