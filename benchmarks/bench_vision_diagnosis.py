"""Why an arm_reach_vision run's image policy works or fails: per iteration, and in its CNN.

For each run folder it prints:

* per iteration (from ``metrics.jsonl``): the local controllers' success rate and the noiseless
  policy's (means over the training conditions), their median final distances, MDGPS's step
  multiplier and the policy–controller KL (medians over conditions), the largest η, the S-step's
  final loss and, for a policy with a state estimate, its RMS error (normalised units);
* at the last checkpoint (or ``--iteration``'s), whether the CNN localises the target: the
  spatial-softmax feature points of random scenes (``ReachTask.random_scenes``: the target anywhere on the table plane, the arm on its
  way to it) are regressed linearly (ridge) onto the target's pixel position in the image on two
  thirds of the scenes; the probe's error on the other third and on the training and held-out
  conditions' first images, in pixels, says whether some feature point tracks the target wherever it
  is or whether the features only tell the training targets apart. For a policy with a state
  estimate it also prints the estimate's error of the tool centre point relative to the target, cm.

Usage:
    python benchmarks/bench_vision_diagnosis.py RUN_DIR [RUN_DIR ...] [--scenes 600] [--seed 11] [--iteration N]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import mujoco
import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from agents.camera import project_to_pixels  # noqa: E402
from agents.panda.model import CAMERA  # noqa: E402
from gps.algorithms.global_policy import observed_indices  # noqa: E402
from gps.evaluation import load_run, load_trained_policy  # noqa: E402
from gps.threads import single_threaded  # noqa: E402


def iteration_table(run_dir: Path) -> None:
    """One line per iteration of the run's metrics."""
    print(f"{'it':>3} {'ctrl succ':>9} {'policy succ':>11} {'ctrl dist':>9} {'policy dist':>11} {'step':>7} "
          f"{'kl_policy':>9} {'max eta':>8} {'sstep loss':>10} {'estimate rms':>12}")
    for line in (run_dir / "metrics.jsonl").read_text().splitlines():
        record = json.loads(line)
        policy_success = np.mean(record.get("policy_success_rate", [np.nan]))
        print(f"{record['iteration']:>3} {np.mean(record['success_rate']):>9.2f} {policy_success:>11.2f} "
              f"{np.median(record['final_distance']):>9.3f} {np.median(record.get('policy_final_distance', [np.nan])):>11.3f} "
              f"{np.median(record['step_mult']):>7.3g} {np.median(record.get('kl_policy', [np.nan])):>9.3g} "
              f"{max(record['eta']):>8.3g} {record.get('policy_loss', np.nan):>10.3g} "
              f"{record.get('policy_prediction_rms', np.nan):>12.3g}")


def scene_inputs(task, states: np.ndarray, images: np.ndarray, names) -> tuple[torch.Tensor, torch.Tensor]:
    obs = states[:, observed_indices(task.agent.layout, names)]
    return torch.as_tensor(images), torch.as_tensor(obs, dtype=torch.float32)


def target_pixels(task, targets: np.ndarray) -> np.ndarray:
    """(n, 2) pixel (column, row) of world points (n, 3) in the task's camera image."""
    model = task.agent.physics.model.ptr
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    camera = task.config.agent.camera
    return project_to_pixels(model, data, CAMERA, targets, camera.height, camera.width)


def probe(run_dir: Path, scenes: int, seed: int, iteration: int | None) -> None:
    """Feature-point probe and state-estimate error at checkpoint ``iteration`` (None: the last)."""
    config, last = load_run(run_dir)
    iteration = last if iteration is None else iteration
    # World points change no image; they give each scene's target (world tool point − relative one).
    task_config = dataclasses.replace(config.task, agent=dataclasses.replace(config.task.agent, world_points=True))
    policy_config = config.algorithm.policy
    train = task_config.build("train")
    test = task_config.build("test")
    # The observed slices keep their sizes with the world points added, so the policy fits this task.
    policy = load_trained_policy(run_dir, config, iteration, train)
    network, normalize = policy.model.network, policy.model.normalize
    layout = train.agent.layout
    states, images = train.random_scenes(scenes, seed)
    sets = {"scenes": (states, images)}
    for name, task in (("train conditions", train), ("test conditions", test)):
        first = np.stack([task.agent.initial_state(c) for c in range(task.agent.n_conditions)])
        camera = task.config.agent.camera
        pictures = np.stack([task.agent.render(c, first[c, layout["joint_pos"]], camera.height, camera.width)
                             for c in range(task.agent.n_conditions)]).transpose(0, 3, 1, 2)
        sets[name] = (first, np.ascontiguousarray(pictures))
    features, pixels, estimates, truths = {}, {}, {}, {}
    with torch.inference_mode():
        for name, (x, pictures) in sets.items():
            image_t, obs_t = scene_inputs(train, x, pictures, policy_config.observed_state)
            features[name] = network.feature_points(image_t).flatten(start_dim=1).numpy().astype(np.float64)
            relative = x[:, layout["ee_points"]][:, :3]
            pixels[name] = target_pixels(train, x[:, layout["ee_world_points"]][:, :3] - relative)
            if getattr(network, "predicted_dim", 0):
                estimate = network.predict(image_t, normalize(obs_t)).numpy().astype(np.float64)
                scale = network.predicted_std.numpy().astype(np.float64), network.predicted_mean.numpy().astype(np.float64)
                estimates[name] = (estimate * scale[0] + scale[1])[:, :3]
                truths[name] = relative
    fit = 2 * scenes // 3
    design = np.hstack([features["scenes"][:fit], np.ones((fit, 1))])
    ridge = 1e-3 * np.eye(design.shape[1])
    weights = np.linalg.solve(design.T @ design + ridge, design.T @ pixels["scenes"][:fit])

    def probe_error(name: str, rows: slice = slice(None)) -> np.ndarray:
        f = features[name][rows]
        return np.linalg.norm(np.hstack([f, np.ones((len(f), 1))]) @ weights - pixels[name][rows], axis=1)

    print(f"iteration {iteration}: linear probe of the target's pixel from the {features['scenes'].shape[1] // 2} "
          f"feature points (fitted on {fit} scenes), error in pixels, median / p90:")
    for name, rows in (("held-out scenes", slice(fit, None)), ("train conditions", slice(None)),
                       ("test conditions", slice(None))):
        error = probe_error("scenes" if name == "held-out scenes" else name, rows)
        print(f"  {name:<17} {np.median(error):6.2f} / {np.quantile(error, 0.9):6.2f}")
    if estimates:
        print("state estimate: tool centre point relative to the target, error in cm, median / p90:")
        for name in sets:
            error = 100 * np.linalg.norm(estimates[name] - truths[name], axis=1)
            print(f"  {name:<17} {np.median(error):6.2f} / {np.quantile(error, 0.9):6.2f}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--scenes", type=int, default=600, help="random scenes for the probe")
    parser.add_argument("--seed", type=int, default=11, help="seed of the probe's scenes")
    parser.add_argument("--iteration", type=int, help="probe this iteration's checkpoint (one the run kept); "
                        "default: the last")
    args = parser.parse_args()
    with single_threaded():
        for run_dir in args.runs:
            print(f"== {run_dir}")
            iteration_table(run_dir)
            probe(run_dir, args.scenes, args.seed, args.iteration)
    return 0


if __name__ == "__main__":
    sys.exit(main())
