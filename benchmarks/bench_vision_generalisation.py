"""Where does a trained arm_reach_vision policy stop generalising? It reaches many fresh targets on the
table plane, and success is split by where a target lies: inside or outside the convex hull of the
training targets, and by its distance to the nearest one.

    python benchmarks/bench_vision_generalisation.py RUN [RUN ...] [--targets 48] [--seed 99]

Each target (drawn with ``planar_reach_conditions`` over the experiment's X_RANGE × Y_RANGE, at least
3 cm from every training target) is one noiseless episode of ``gps.load_run(RUN).policy()`` in the
run's gymnasium environment, from the target's own initial configuration, as ``gps eval``'s first
episode of a condition. Prints one line per run and the pooled table.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MUJOCO_GL", "egl")


def fresh_targets(task_config, n: int, seed: int):
    """``n`` planar conditions of arm_reach_vision's region, 3 cm from every training target."""
    from agents.panda.conditions import planar_reach_conditions
    from hyperparams import arm_reach_vision as vision

    return planar_reach_conditions(n, seed=seed, height=vision.PLANE_HEIGHT, x_range=vision.X_RANGE,
                                   y_range=vision.Y_RANGE, min_separation=0.03,
                                   exclude=tuple(task_config.agent.conditions))


def reach_fresh_targets(run_dir: Path, n: int, seed: int) -> list[dict]:
    """One episode per fresh target: its position, whether it is inside the training hull, the distance
    to the nearest training target, the final distance and success."""
    from scipy.spatial import Delaunay

    import gps
    from agents.gym_env import GPSTaskEnv

    run = gps.load_run(run_dir)
    config = run.config
    targets = fresh_targets(config.task, n, seed)
    task_config = dataclasses.replace(config.task, test_conditions=targets)
    env = GPSTaskEnv(hyperparams=config.task_name, task_config=task_config, algorithm=config.algorithm_name,
                     conditions="test")
    policy = run.policy()
    training = np.array([c.target for c in config.task.agent.conditions])[:, :2]
    hull = Delaunay(training)
    rows = []
    for condition, target in enumerate(targets):
        obs, _ = env.reset(options={"condition": condition})
        for _ in range(env.agent.T):
            obs, _, _, _, info = env.step(policy.predict(obs))
        xy = np.asarray(target.target)[:2]
        rows.append({"target": xy, "inside": bool(hull.find_simplex(xy) >= 0),
                     "nearest": float(np.min(np.linalg.norm(training - xy, axis=1))),
                     "final_distance": float(info["final_distance"]), "success": bool(info["is_success"])})
    return rows


def summary(rows: list[dict], label: str) -> str:
    if not rows:
        return f"{label:<32}   0 targets"
    success = np.mean([r["success"] for r in rows])
    distance = np.median([r["final_distance"] for r in rows])
    return f"{label:<32} {len(rows):>3} targets  success {success:6.1%}  median final distance {100 * distance:5.2f} cm"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--targets", type=int, default=48)
    parser.add_argument("--seed", type=int, default=99)
    args = parser.parse_args()
    pooled = []
    for run_dir in args.runs:
        rows = reach_fresh_targets(run_dir, args.targets, args.seed)
        pooled += rows
        inside = [r for r in rows if r["inside"]]
        outside = [r for r in rows if not r["inside"]]
        print(f"{run_dir}: inside {np.mean([r['success'] for r in inside]) if inside else float('nan'):.1%} "
              f"of {len(inside)}, outside {np.mean([r['success'] for r in outside]) if outside else float('nan'):.1%} "
              f"of {len(outside)}", flush=True)
    print(f"\npooled over {len(args.runs)} run(s), {args.targets} fresh targets each (seed {args.seed}):")
    print(summary(pooled, "all"))
    print(summary([r for r in pooled if r["inside"]], "inside the training hull"))
    print(summary([r for r in pooled if not r["inside"]], "outside the training hull"))
    for low, high in ((0.03, 0.05), (0.05, 0.07), (0.07, 1.0)):
        print(summary([r for r in pooled if low <= r["nearest"] < high],
                      f"nearest training target {100 * low:.0f}-{100 * high:.0f} cm" if high < 1 else
                      f"nearest training target >= {100 * low:.0f} cm"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
