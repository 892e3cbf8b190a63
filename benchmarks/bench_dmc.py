"""dm_control reacher-hard with TrajOpt and MDGPS: success and the suite's own return, per seed.

For each seed: ``gps run experiments/dmc_reacher_hard --seed S`` (TrajOpt, 8 suite seeds) and
``gps eval --conditions train`` of its local controllers; then ``gps run
experiments/dmc_reacher_hard_mdgps --seed S`` (MDGPS, 48 suite seeds) and ``gps eval`` of its global
policy on the training seeds and on the held-out ones. Printed per run: the first iteration at which
every training condition's samples all reached the target (the suite's radius, 2.5 cm, at the last
of the T = 100 training steps), the noiseless success rate at step T, and the mean suite return
(the sum of the suite's reward over its 1000-step episode; beyond step T a local controller keeps its
last step's gains, the global policy keeps running) with its minimum.

Usage: python benchmarks/bench_dmc.py [--seeds 0 1 2] [--algorithms traj_opt mdgps] [--out DIR]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import gps  # noqa: E402
from benchmarks.runs import timed_run  # noqa: E402

EXPERIMENTS = {"traj_opt": ("dmc_reacher_hard", ("train",)), "mdgps": ("dmc_reacher_hard_mdgps", ("train", "test"))}


def describe(record: dict) -> str:
    """Success rate, episodes and suite return (mean, min) of an evaluation record."""
    overall = record["overall"]
    returns = [summary["mean_suite_return"] for summary in record["per_condition"]]
    return (f"{record['conditions']}: success {100 * overall['success_rate']:.0f} % of {overall['episodes']}, "
            f"suite return mean {overall['mean_suite_return']:.0f}, min {min(returns):.0f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--algorithms", nargs="+", choices=list(EXPERIMENTS), default=list(EXPERIMENTS))
    parser.add_argument("--iterations", type=int, default=None)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="bench_dmc_"))
    for algorithm in args.algorithms:
        experiment, condition_sets = EXPERIMENTS[algorithm]
        exp_dir = ROOT / "experiments" / experiment
        for seed in args.seeds:
            run_dir = out / f"{experiment}-seed{seed}"
            _, records, wall = timed_run(exp_dir, run_dir, seed, args.iterations)
            solved = next((r["iteration"] for r in records if min(r["success_rate"]) == 1.0), None)
            evaluations = [describe(gps.load_run(run_dir).evaluate(conditions=which, episodes=1, seed=seed))
                           for which in condition_sets]
            print(f"{algorithm} seed {seed}: {len(records)} iterations in {wall:.0f} s, every training condition's "
                  f"samples in the target from iteration {solved}; " + "; ".join(evaluations), flush=True)
    print(f"runs in {out}")


if __name__ == "__main__":
    main()
