"""arm_reach_mdgps (or another GPS experiment) end to end: train per seed, then evaluate the global policy.

For each seed: ``gps run EXPERIMENT --seed S``, then ``gps eval`` on the training conditions and on the
held-out test conditions, printing the success rates (final distance < 0.05 m), the per-phase median
seconds and the wall time.

Usage: python benchmarks/bench_mdgps.py [--experiment experiments/arm_reach_mdgps] [--seeds 0 1]
       [--episodes 5] [--out DIR]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import gps  # noqa: E402
from benchmarks.runs import timed_run  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--experiment", type=Path, default=ROOT / "experiments" / "arm_reach_mdgps")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--episodes", type=int, default=5, help="evaluation episodes per condition")
    parser.add_argument("--iterations", type=int, default=None)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="bench_gps_"))
    for seed in args.seeds:
        run_dir = out / f"seed{seed}"
        _, records, wall = timed_run(args.experiment, run_dir, seed, args.iterations)
        phases = {name: statistics.median(r["seconds"][name] for r in records if name in r["seconds"])
                  for name in records[-1]["seconds"]}
        train = gps.load_run(run_dir).evaluate(conditions="train", episodes=args.episodes, seed=seed)["overall"]
        test = gps.load_run(run_dir).evaluate(conditions="test", episodes=args.episodes, seed=seed)["overall"]
        print(f"seed {seed}: {len(records)} iterations in {wall:.0f} s; global policy success "
              f"train {100 * train['success_rate']:.0f} % ({train['episodes']} episodes, mean "
              f"{train['mean_final_distance']:.4f} m, max {train['max_final_distance']:.4f} m), "
              f"held-out {100 * test['success_rate']:.0f} % ({test['episodes']} episodes, mean "
              f"{test['mean_final_distance']:.4f} m, max {test['max_final_distance']:.4f} m)")
        print("  median seconds per iteration: " + ", ".join(f"{k} {v:.2f}" for k, v in phases.items()))
    print(f"runs in {out}")


if __name__ == "__main__":
    main()
