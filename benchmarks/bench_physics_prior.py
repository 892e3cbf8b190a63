"""What the physics dynamics prior buys: env steps for an experiment (``arm_reach``) to bring every condition
under its success distance with the GMM prior, the physics prior and both, at 5 and at 2 samples per condition.

The variants differ only in ``algorithm.local.dynamics.prior`` (``gps.dynamics.physics_prior``):

* ``gmm``: the mixture over the buffered (x, u, x') tuples (the experiment as configured);
* ``physics``: the agent's control step linearised around each iteration's mean trajectory, as the
  NIW prior's mean, with a covariance from the samples' spread (no buffer, no mixture);
* ``gmm+physics``: both priors pooled as two sets of pseudo-observations.

Each run is ``gps run EXPERIMENT --seed S --set task.samples_per_condition=N --set
algorithm.local.dynamics.prior=P`` in its own process. A run counts as solved at the first iteration
whose record has every condition's success rate at 100 % (every sample ends within the task's success
distance: 5 cm for arm_reach); its env steps are that record's ``env_steps_total`` (iterations ×
conditions × samples × T). With ``--stop-at-success`` (the default) a run is ended there, since
later iterations do not change the figure. The script prints one line per run, then per (prior,
samples) the seeds solved and the median and each seed's env steps.

Usage:
    python benchmarks/bench_physics_prior.py [--experiment experiments/arm_reach] [--seeds 0-2]
        [--samples 5,2] [--priors gmm,physics,gmm+physics] [--iterations 15] [--jobs 1] [--out DIR]
        [--no-stop-at-success] [--set KEY=VALUE ...]

``--set`` passes further overrides to every run (e.g. ``algorithm.local.dynamics.physics_strength=5``).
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

PRIORS = ("gmm", "physics", "gmm+physics")


@dataclass
class PriorRun:
    """One (prior, samples, seed) run: exit status, per-iteration success rates and env steps."""

    prior: str
    samples: int
    seed: int
    exit_status: int = 0
    seconds: float = 0.0
    stopped_at_success: bool = False
    error: str = ""
    success: list[list[float]] = field(default_factory=list)
    env_steps: list[int] = field(default_factory=list)
    final_distance: list[list[float]] = field(default_factory=list)

    def solved_at(self) -> int | None:
        """The first iteration with every condition at 100 % success; None if none."""
        for iteration, rates in enumerate(self.success):
            if all(rate >= 1.0 for rate in rates):
                return iteration
        return None

    def steps_to_solve(self) -> int | None:
        iteration = self.solved_at()
        return None if iteration is None else self.env_steps[iteration]


def read_metrics(path: Path) -> list[dict]:
    """The complete records of a metrics.jsonl written so far (a half-written last line is skipped)."""
    records = []
    for line in path.read_text().splitlines() if path.is_file() else []:
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError:
            break
    return records


def solved(records: list[dict]) -> bool:
    return any(all(rate >= 1.0 for rate in record["success_rate"]) for record in records)


def run_prior(prior: str, samples: int, seed: int, args: argparse.Namespace, out: Path) -> PriorRun:
    run_dir = out / f"{prior.replace('+', '_')}-n{samples}-seed{seed:03d}"
    command = gps_command("--quiet", "run", str(args.experiment), "--seed", str(seed), "--out", str(run_dir),
                          "--iterations", str(args.iterations),
                          "--set", f"task.samples_per_condition={samples}",
                          "--set", f"algorithm.local.dynamics.prior={prior}",
                          *[item for override in args.set for item in ("--set", override)])
    started = time.perf_counter()
    metrics = run_dir / "metrics.jsonl"
    result = PriorRun(prior=prior, samples=samples, seed=seed)
    with tempfile.TemporaryFile(mode="w+") as stderr:
        process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=stderr, text=True, cwd=ROOT,
                                   env=run_environment())
        while process.poll() is None:
            try:
                process.wait(timeout=2.0)
            except subprocess.TimeoutExpired:
                if args.stop_at_success and solved(read_metrics(metrics)):
                    process.terminate()  # this run's own process, by its handle
                    process.wait()
                    result.stopped_at_success = True
        result.exit_status = 0 if result.stopped_at_success else process.returncode
        stderr.seek(0)
        lines = stderr.read().strip().splitlines()
        result.error = lines[-1] if result.exit_status and lines else ""
    result.seconds = time.perf_counter() - started
    for record in read_metrics(metrics):
        result.success.append(record["success_rate"])
        result.env_steps.append(int(record["env_steps_total"]))
        result.final_distance.append(record.get("final_distance", []))
    return result


def print_run(run: PriorRun) -> None:
    iteration = run.solved_at()
    worst = max(run.final_distance[-1]) if run.final_distance and run.final_distance[-1] else float("nan")
    print(f"{run.prior:>12} {run.samples:>7} {run.seed:>4} {run.exit_status:>4} {len(run.success):>5} "
          f"{'-' if iteration is None else iteration:>7} {run.steps_to_solve() or '-':>9} {worst:>9.3f} "
          f"{run.seconds:>6.0f}  {run.error}", flush=True)


def print_summary(runs: list[PriorRun], args: argparse.Namespace) -> None:
    print(f"\nenv steps to bring every condition under the success distance ({args.iterations} iterations at most)")
    print(f"{'prior':>12} {'samples':>7} {'solved':>6} {'median':>9}  per seed")
    for samples in args.samples:
        for prior in args.priors:
            chosen = [r for r in runs if r.prior == prior and r.samples == samples]
            steps = [r.steps_to_solve() for r in chosen]
            done = [s for s in steps if s is not None]
            # Unsolved runs count as more than any solved one: the median is reported only when
            # at least half the seeds solved.
            median = statistics.median(done + [float("inf")] * (len(steps) - len(done))) if steps else float("nan")
            cells = " ".join(f"s{r.seed}:{s if s is not None else '>' + str(r.env_steps[-1] if r.env_steps else 0)}"
                             for r, s in zip(chosen, steps))
            median_text = "-" if median == float("inf") else f"{median:.0f}"
            print(f"{prior:>12} {samples:>7} {len(done):>3}/{len(steps):<2} {median_text:>9}  {cells}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--experiment", type=Path, default=ROOT / "experiments" / "arm_reach")
    parser.add_argument("--seeds", type=parse_seeds, default=parse_seeds("0-2"))
    parser.add_argument("--samples", type=lambda text: [int(v) for v in text.split(",")], default=[5, 2])
    parser.add_argument("--priors", type=lambda text: text.split(","), default=list(PRIORS))
    parser.add_argument("--iterations", type=int, default=15)
    parser.add_argument("--jobs", type=int, default=1, help="runs at a time (each run is single-threaded)")
    parser.add_argument("--out", type=Path, help="folder for the runs (default: a new temporary folder)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a further override for every run (repeatable)")
    parser.add_argument("--no-stop-at-success", dest="stop_at_success", action="store_false",
                        help="run every iteration even after every condition succeeded")
    args = parser.parse_args()
    unknown = [p for p in args.priors if p not in PRIORS]
    if unknown:
        parser.error(f"unknown prior(s) {', '.join(unknown)}; choose from {', '.join(PRIORS)}")
    if any(n < 1 for n in args.samples):
        parser.error("--samples must be positive integers")
    out = args.out or Path(tempfile.mkdtemp(prefix="bench_physics_prior_"))
    out.mkdir(parents=True, exist_ok=True)
    print(f"{args.experiment}: priors {', '.join(args.priors)}, samples {args.samples}, seeds {args.seeds}, "
          f"{args.iterations} iterations at most{', ' + ' '.join(args.set) if args.set else ''}, runs under {out}",
          flush=True)
    print(f"{'prior':>12} {'samples':>7} {'seed':>4} {'exit':>4} {'iters':>5} {'solved@':>7} {'env steps':>9} "
          f"{'worst [m]':>9} {'secs':>6}", flush=True)
    jobs = [(prior, samples, seed) for seed in args.seeds for samples in args.samples for prior in args.priors]

    def one(job):
        run = run_prior(*job, args, out)
        print_run(run)
        return run

    with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        runs = list(pool.map(one, jobs))
    print_summary(runs, args)
    return 0 if all(r.exit_status == 0 for r in runs) else 1


if __name__ == "__main__":
    sys.exit(main())
