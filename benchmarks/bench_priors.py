"""What the GMM dynamics prior is worth: one experiment with the mixture prior, a single-cluster prior and
no prior, on the same seeds and samples.

The three variants differ only in the dynamics fit (``algorithm.local.dynamics``):

* ``gmm``: the experiment as configured, a Gaussian mixture over the buffered (x, u, x') tuples whose
  clusters follow the contacts' piecewise dynamics;
* ``single``: ``max_clusters = 1``, one Gaussian over all buffered tuples, i.e. a global linear model
  as the prior of every step;
* ``none``: ``prior = "none"``, plain per-step regression on the iteration's samples, held up only by
  the ridge (5 samples against dX + dU = 33 regressors for peg_insert).

Each run is ``gps run EXPERIMENT --seed S --set ...`` in its own process. The script prints, per
variant and seed, every iteration's success (conditions at 100 % / the mean success rate over the
training conditions) and mean cost, then per variant: the first iteration at which each condition
had reached 100 % at least once, whether every condition is at 100 % at the last iteration, and the
final mean cost.

Usage:
    python benchmarks/bench_priors.py [--experiment experiments/peg_insert] [--seeds 0-2]
        [--iterations 15] [--variants gmm,single,none] [--jobs 1] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from bench_seeds import ROOT, gps_command, parse_seeds, run_environment

#: The dotted overrides of each variant.
VARIANTS = {
    "gmm": (),
    "single": ("algorithm.local.dynamics.max_clusters=1",),
    "none": ("algorithm.local.dynamics.prior=none",),
}


@dataclass
class VariantRun:
    """One (variant, seed) run: its exit status and, per iteration, success rates and costs per condition."""

    variant: str
    seed: int
    exit_status: int = 0
    seconds: float = 0.0
    error: str = ""
    success: list[list[float]] = field(default_factory=list)
    cost: list[list[float]] = field(default_factory=list)

    def first_reached(self) -> int | None:
        """The first iteration by which every condition has been at 100 % at least once; None if never."""
        if not self.success:
            return None
        reached = [False] * len(self.success[0])
        for iteration, rates in enumerate(self.success):
            reached = [was or rate >= 1.0 for was, rate in zip(reached, rates)]
            if all(reached):
                return iteration
        return None

    def solved_at_end(self) -> bool:
        return bool(self.success) and all(rate >= 1.0 for rate in self.success[-1])


def run_variant(variant: str, seed: int, args: argparse.Namespace, out: Path) -> VariantRun:
    run_dir = out / f"{variant}-seed{seed:03d}"
    overrides = [item for override in VARIANTS[variant] for item in ("--set", override)]
    command = gps_command("--quiet", "run", str(args.experiment), "--seed", str(seed), "--out", str(run_dir),
                          "--iterations", str(args.iterations), *overrides)
    started = time.perf_counter()
    process = subprocess.run(command, capture_output=True, text=True, cwd=ROOT, env=run_environment())
    result = VariantRun(variant=variant, seed=seed, exit_status=process.returncode,
                        seconds=time.perf_counter() - started,
                        error=process.stderr.strip().splitlines()[-1] if process.returncode else "")
    metrics = run_dir / "metrics.jsonl"
    for line in metrics.read_text().splitlines() if metrics.is_file() else []:
        record = json.loads(line)
        result.success.append(record["success_rate"])
        result.cost.append(record["cost"])
    return result


def print_report(runs: list[VariantRun], args: argparse.Namespace) -> None:
    by_key = {(r.variant, r.seed): r for r in runs}
    print("\nper iteration: conditions at 100 % / mean success rate, and mean cost over the training conditions")
    for variant in args.variants:
        print(f"\n{variant}")
        print(f"{'it':>3} " + " ".join(f"{'seed ' + str(s):>17}" for s in args.seeds))
        for iteration in range(args.iterations):
            cells = []
            for seed in args.seeds:
                run = by_key[(variant, seed)]
                if iteration < len(run.success):
                    rates, costs = run.success[iteration], run.cost[iteration]
                    solved = sum(rate >= 1.0 for rate in rates)
                    cells.append(f"{solved}/{len(rates)} {statistics.fmean(rates):4.0%} {statistics.fmean(costs):6.1f}")
                else:
                    cells.append(f"{'-':>17}")
            print(f"{iteration:>3} " + " ".join(f"{cell:>17}" for cell in cells))
    print(f"\n{'variant':>7} {'seed':>4} {'exit':>4} {'all reached@':>12} {'all at end':>10} {'final cost':>10} {'secs':>6}")
    for run in runs:
        reached = run.first_reached()
        final_cost = statistics.fmean(run.cost[-1]) if run.cost else float("nan")
        print(f"{run.variant:>7} {run.seed:>4} {run.exit_status:>4} {'-' if reached is None else reached:>12} "
              f"{'yes' if run.solved_at_end() else 'no':>10} {final_cost:>10.2f} {run.seconds:>6.0f}  {run.error}")
    for variant in args.variants:
        chosen = [r for r in runs if r.variant == variant]
        reached = sum(r.first_reached() is not None for r in chosen)
        at_end = sum(r.solved_at_end() for r in chosen)
        print(f"{variant}: {reached}/{len(chosen)} seeds bring every condition to 100 % at some iteration, "
              f"{at_end}/{len(chosen)} have every condition at 100 % at the last one")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--experiment", type=Path, default=ROOT / "experiments" / "peg_insert")
    parser.add_argument("--seeds", type=parse_seeds, default=parse_seeds("0-2"))
    parser.add_argument("--iterations", type=int, default=15)
    parser.add_argument("--variants", type=lambda text: text.split(","), default=list(VARIANTS))
    parser.add_argument("--jobs", type=int, default=1, help="runs at a time (each run is single-threaded)")
    parser.add_argument("--out", type=Path, help="folder for the runs (default: a new temporary folder)")
    args = parser.parse_args()
    unknown = [v for v in args.variants if v not in VARIANTS]
    if unknown:
        parser.error(f"unknown variant(s) {', '.join(unknown)}; choose from {', '.join(VARIANTS)}")
    out = args.out or Path(tempfile.mkdtemp(prefix="bench_priors_"))
    out.mkdir(parents=True, exist_ok=True)
    print(f"{args.experiment}: variants {', '.join(args.variants)}, seeds {args.seeds}, {args.iterations} "
          f"iterations, runs under {out}", flush=True)
    jobs = [(variant, seed) for variant in args.variants for seed in args.seeds]
    with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        runs = list(pool.map(lambda job: run_variant(*job, args, out), jobs))
    print_report(runs, args)
    return 0 if all(r.exit_status == 0 for r in runs) else 1


if __name__ == "__main__":
    sys.exit(main())
