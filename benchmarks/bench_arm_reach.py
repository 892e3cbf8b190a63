"""arm_reach end to end: convergence per seed and the median seconds per phase per iteration.

Runs ``gps run experiments/arm_reach`` (through the same runner) for each seed and prints:
* per seed, the first iteration at which every condition's mean final distance is below 0.05 m;
* the median seconds per phase over all iterations of all seeds (sampling, dynamics, cost, cstep,
  outside sampling) and the median C-step backward passes;
* raw ``mujoco.mj_step`` throughput and the ratio of the sampling phase to raw simulation of the
  same number of physics steps.

Usage: python benchmarks/bench_arm_reach.py [--seeds 0 1 2] [--iterations 12] [--out DIR]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.runs import timed_run  # noqa: E402

SUCCESS = 0.05


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--iterations", type=int, default=12)
    parser.add_argument("--out", type=Path, default=None, help="folder for the runs (default: a temporary one)")
    args = parser.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="bench_arm_reach_"))
    experiment = ROOT / "experiments" / "arm_reach"

    phases: dict[str, list[float]] = {}
    passes: list[float] = []
    sampling_steps = None
    for seed in args.seeds:
        config, records, wall = timed_run(experiment, out / f"seed{seed}", seed, args.iterations)
        solved = next((r["iteration"] for r in records if max(r["final_distance"]) < SUCCESS), None)
        final = ", ".join(f"{d:.4f}" for d in records[-1]["final_distance"])
        print(f"seed {seed}: all conditions below {SUCCESS} m from iteration "
              f"{solved if solved is not None else 'never'}; last iteration's final distances [{final}] m; "
              f"wall {wall:.1f} s for {len(records)} iterations")
        for r in records:
            for name, value in r["seconds"].items():
                phases.setdefault(name, []).append(value)
            phases.setdefault("outside_sampling", []).append(r["seconds"]["total"] - r["seconds"]["sampling"])
            passes.extend(r.get("cstep_backward_passes", []))
        sampling_steps = records[0]["env_steps_total"]

    print("\nmedian seconds per iteration (all seeds, all iterations):")
    for name, values in phases.items():
        print(f"  {name:18s} {statistics.median(values):.3f}")
    if passes:
        print(f"  C-step backward passes per condition: median {statistics.median(passes):.0f}")

    from agents.panda.reach import PandaReachAgent

    agent = PandaReachAgent(config.task.agent)
    throughput = statistics.median(agent.raw_step_throughput(20000) for _ in range(5))
    physics_steps = sampling_steps * agent.config.substeps
    raw_seconds = physics_steps / throughput
    sampling = statistics.median(phases["sampling"])
    print(f"\nraw mj_step: {throughput:,.0f} steps/s; one iteration's {physics_steps:,} physics steps "
          f"take {raw_seconds:.3f} s raw; the sampling phase takes {sampling:.3f} s "
          f"(ratio {sampling / raw_seconds:.2f})")
    print(f"runs in {out}")


if __name__ == "__main__":
    main()
