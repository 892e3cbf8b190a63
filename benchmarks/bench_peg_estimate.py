"""How precisely does peg_insert_vision's policy estimate the peg points relative to the hole?

An offline regression on the run's own random scenes (``PegTask.random_scenes``: the hole anywhere
on the table, the peg above or in it, the joints perturbed), no rollouts: the policy's network
(:class:`gps.policy_opt.networks.VisuomotorNetwork` as peg_insert_vision builds it) is trained for
``--steps`` steps on the estimate's regression alone and tested on scenes it never saw. The error
is that of the peg tip relative to the hole's bottom — what decides whether the peg goes in.

Three estimators, the first two ablations:

* ``joints``: observing the joint angles and velocities only, through the predictor's MLP alone —
  the estimate must learn the arm's forward kinematics and subtract the hole's position from it;
* ``joints + world points``: also observing the peg points' world positions (the arm's kinematics,
  ``PandaPegConfig.world_points``), MLP alone;
* ``joints + world points, linear path``: the policy's predictor — MLP plus a linear map of the
  observed state, which carries the world positions exactly, so the image has only to show where the
  hole is.

Usage: MUJOCO_GL=egl python benchmarks/bench_peg_estimate.py [--scenes 2000] [--steps 5000] [--seed 0]
       [--estimators joints,world,policy] [--whole-arm-camera]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

if __package__ in (None, ""):  # run as a script: make the repository root importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agents.panda.model import PandaSceneConfig  # noqa: E402
from gps.algorithms.global_policy import observed_indices  # noqa: E402
from gps.policy_opt.networks import build_network  # noqa: E402
from hyperparams import peg_insert_vision  # noqa: E402

TEST_SCENES = 400


class _Zero(torch.nn.Module):
    """Replaces the predictor's linear path in the MLP-only ablations: (B, d) → (B, out) zeros."""

    def __init__(self, out: int) -> None:
        super().__init__()
        self.out = out

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        return state.new_zeros(len(state), self.out)


def tip_errors(states: np.ndarray, images: np.ndarray, layout, observed: tuple[str, ...], linear: bool,
               n_train: int, steps: int, seed: int) -> np.ndarray:
    """Test errors of the tip estimate, (TEST_SCENES,) metres, after training on the first n_train scenes."""
    policy = peg_insert_vision.algorithms["mdgps"].policy
    obs = states[:, observed_indices(layout, observed)].astype(np.float32)
    target = states[:, observed_indices(layout, policy.predicted_state)]
    torch.manual_seed(seed)
    network = build_network(dataclasses.replace(policy.network, predicted_dim=target.shape[1]), obs.shape[1],
                            7, image_shape=images.shape[1:])
    if not linear:
        network.predictor_linear = _Zero(target.shape[1])
    obs_mean, obs_std = obs[:n_train].mean(0), obs[:n_train].std(0) + 1e-6
    mean, std = target[:n_train].mean(0), target[:n_train].std(0)
    x = torch.as_tensor((obs - obs_mean) / obs_std)
    y = torch.as_tensor((target - mean) / std, dtype=torch.float32)
    pixels = torch.as_tensor(images)
    optimizer = torch.optim.Adam(network.parameters(), policy.sstep.learning_rate)
    generator = torch.Generator().manual_seed(seed)
    for _ in range(steps):
        rows = torch.randint(0, n_train, (policy.sstep.batch_size,), generator=generator)
        loss = ((network.predict(pixels[rows], x[rows]) - y[rows]) ** 2).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    with torch.no_grad():
        estimate = network.predict(pixels[n_train:], x[n_train:]).numpy() * std + mean
    return np.linalg.norm((estimate - target[n_train:])[:, :3], axis=1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=2000, help="training scenes (peg_insert_vision draws 2000)")
    parser.add_argument("--steps", type=int, default=5000, help="gradient steps")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--estimators", default="joints,world,policy",
                        help="comma-separated: joints, world (both MLP only), policy (the policy's predictor)")
    parser.add_argument("--whole-arm-camera", action="store_true",
                        help="the scene's default camera framing (the whole arm) instead of the experiment's")
    args = parser.parse_args()
    if args.scenes < 1 or args.steps < 1:
        parser.error(f"--scenes and --steps must be at least 1, got {args.scenes} and {args.steps}")
    chosen = args.estimators.split(",")
    if not chosen or set(chosen) - {"joints", "world", "policy"}:
        parser.error(f"--estimators must name joints, world or policy, got {args.estimators!r}")
    torch.set_num_threads(1)
    config = peg_insert_vision.task
    if args.whole_arm_camera:
        default = PandaSceneConfig()
        config = dataclasses.replace(config, agent=dataclasses.replace(
            config.agent, camera_lookat=default.camera_lookat, camera_fovy=default.camera_fovy))
    task = config.build()
    states, images = task.random_scenes(args.scenes + TEST_SCENES, seed=args.seed)
    print(f"{args.scenes} training and {TEST_SCENES} test scenes, {args.steps} steps of batch "
          f"{peg_insert_vision.algorithms['mdgps'].policy.sstep.batch_size}, cores {os.cpu_count()}, "
          f"load {os.getloadavg()[0]:.1f}, camera lookat {config.agent.camera_lookat}, fovy {config.agent.camera_fovy}")
    print(f"{'estimator':>36} {'tip error median':>17} {'p90':>6}  (mm, test scenes)")
    joints = ("joint_pos", "joint_vel")
    world = peg_insert_vision.algorithms["mdgps"].policy.observed_state
    estimators = {"joints": ("joints", joints, False), "world": ("joints + world points", world, False),
                  "policy": ("joints + world points, linear path", world, True)}
    for name, observed, linear in (estimators[key] for key in chosen):
        started = time.perf_counter()
        errors = tip_errors(states, images, task.layout, observed, linear, args.scenes, args.steps, args.seed) * 1000
        print(f"{name:>36} {np.median(errors):>17.1f} {np.percentile(errors, 90):>6.1f}  "
              f"({time.perf_counter() - started:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
