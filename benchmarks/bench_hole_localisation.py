"""How well can peg_insert_vision's conv net locate a held-out hole from its camera image?

An offline regression, no rollouts: images of the peg scene at rest (the peg upright 5–14 cm above
the hole, the joints perturbed by N(0, 0.02²) rad) are rendered for a set of training holes, and the
policy's backbone and spatial softmax (three 16-channel 3×3 convolutions, the first strided; one
keypoint per channel) with a (128, 128) MLP on [keypoints, joint angles] are trained to predict the
hole's (x, y). The error is then measured on peg_insert's 8 held-out holes.

Trained on peg_insert_vision's 8 holes, the net tells them apart but does not locate a new one;
trained on random holes over the table it does. That is why peg_insert_vision's policy estimates
the peg points from its image with a regression on random scenes (``predicted_state``, ``scenes``).

Usage: python benchmarks/bench_hole_localisation.py [--random-holes 0 192] [--size 48] [--steps 3000]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from agents.panda import peg, peg_conditions
from gps.policy_opt.networks import MLP, ConvBackbone
from gps.policy_opt.spatial_softmax import SpatialSoftmax
from hyperparams.peg_insert_mdgps import HOLES

HEIGHTS = (0.14, 0.10, 0.07, 0.05)  # tip above the hole's bottom, metres
TABLE_PATCH = ((0.35, -0.24), (0.7, 0.12))  # where random training holes are drawn, metres


def render_holes(holes, per_pose: int, size: int, rng: np.random.Generator):
    """Images (n, 3, size, size) uint8, joint angles (n, 7) and hole (x, y) (n, 2) of the peg at rest
    above each hole at each height; the first image of each pose unperturbed, the rest perturbed."""
    conditions = peg_conditions.peg_conditions([h for h in holes for _ in HEIGHTS], [(0, 0, z) for _ in holes for z in HEIGHTS])
    agent = peg.PandaPegAgent(peg.PandaPegConfig(conditions=conditions, camera=None))
    images, joints, targets = [], [], []
    for c, condition in enumerate(conditions):
        for k in range(per_pose):
            q = np.asarray(condition.initial_qpos) + (rng.normal(0.0, 0.02, 7) if k else 0.0)
            images.append(agent.render(c, q, size, size))
            joints.append(q)
            targets.append(condition.hole)
    return (np.stack(images).transpose(0, 3, 1, 2), np.asarray(joints, np.float32),
            np.asarray(targets, np.float32))


def train_and_test(random_holes: int, size: int, steps: int, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    if random_holes:
        low, high = np.asarray(TABLE_PATCH)
        holes = [tuple(h) for h in rng.uniform(low, high, (random_holes, 2))]
        train = render_holes(holes, max(1, 96 // random_holes), size, rng)
    else:
        train = render_holes(HOLES, 12, size, rng)
    test = render_holes(peg_conditions.TEST_HOLES, 3, size, rng)
    torch.manual_seed(seed)
    backbone = ConvBackbone((3, size, size), (16, 16, 16), 3, 2)
    softmax = SpatialSoftmax(backbone.output_shape(), None, 1.0, True)
    head = MLP(2 * 16 + 7, 2, (128, 128))
    parameters = [*backbone.parameters(), *softmax.parameters(), *head.parameters()]
    optimizer = torch.optim.Adam(parameters, 1e-3)
    mean, std = train[2].mean(0), train[2].std(0)

    def predict(images, joints):
        points = softmax(backbone(torch.as_tensor(images).float() / 255)).flatten(1)
        return head(torch.cat([points, torch.as_tensor(joints)], 1))

    target = torch.as_tensor((train[2] - mean) / std)
    generator = torch.Generator().manual_seed(seed)
    for _ in range(steps):
        rows = torch.randint(0, len(target), (64,), generator=generator)
        loss = ((predict(train[0][rows], train[1][rows]) - target[rows]) ** 2).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    with torch.no_grad():
        errors = {name: np.linalg.norm(predict(images, joints).numpy() * std + mean - holes, axis=1) * 1000
                  for name, (images, joints, holes) in (("train", train), ("test", test))}
    return {"images": len(target), **{f"{name} median": float(np.median(e)) for name, e in errors.items()},
            **{f"{name} p90": float(np.percentile(e, 90)) for name, e in errors.items()}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--random-holes", type=int, nargs="+", default=[0, 192],
                        help="training sets: 0 = peg_insert_vision's 8 holes, N = N random holes")
    parser.add_argument("--size", type=int, default=48, help="image size, pixels")
    parser.add_argument("--steps", type=int, default=3000, help="gradient steps")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(f"{'training holes':>16} {'images':>7} {'train median':>13} {'test median':>12} {'test p90':>9}  (mm)")
    for count in args.random_holes:
        started = time.perf_counter()
        result = train_and_test(count, args.size, args.steps, args.seed)
        name = f"{count} random" if count else "the 8 of the run"
        print(f"{name:>16} {result['images']:>7} {result['train median']:>13.1f} {result['test median']:>12.1f} "
              f"{result['test p90']:>9.1f}  ({time.perf_counter() - started:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
