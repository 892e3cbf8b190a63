"""A seed sweep: does an experiment train on every seed, and how fast?

Runs ``gps run EXPERIMENT --seed S`` as a separate process for each seed (exactly what a user runs)
and prints per seed: the exit status, the first iteration at which every training condition is
solved, the final worst task figure, the largest η of any C-step, the minutes of training (the sum
of its iterations' ``seconds.total``) and the warnings the run logged; then the distribution over
seeds. A condition counts as solved at an iteration when its
``success_rate`` in ``metrics.jsonl`` is 1 or, for runs that record no success rate, when the mean
``final_distance`` of its samples is below ``--success-distance``.

With ``--eval`` each finished run of a global-policy algorithm is also evaluated
(``gps eval RUN --conditions train|test --episodes 3``) and the success rates are printed.

Usage:
    python benchmarks/bench_seeds.py [--experiment experiments/arm_reach] [--seeds 0-29]
        [--iterations 15] [--jobs 2] [--out DIR] [--eval] [--set KEY=VALUE ...]
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


@dataclass
class SeedResult:
    """What one seed's run gave."""

    seed: int
    exit_status: int
    seconds: float
    iterations: int = 0
    first_solved: int | None = None
    solved_at_end: bool = False
    final_worst: float = float("nan")
    max_eta: float = float("nan")
    training_minutes: float = float("nan")
    warnings: list[str] = field(default_factory=list)
    error: str = ""
    eval_train: float | None = None
    eval_test: float | None = None


def parse_seeds(text: str) -> list[int]:
    """``"0-29"``, ``"3,5,8"`` or ``"0-4,10"`` → a sorted list of seeds."""
    seeds: set[int] = set()
    for part in text.split(","):
        low, _, high = part.partition("-")
        seeds.update(range(int(low), int(high or low) + 1))
    return sorted(seeds)


def solved(record: dict, success_distance: float) -> list[bool]:
    """Per training condition, whether this iteration's samples solve it."""
    if "success_rate" in record:
        return [rate >= 1.0 for rate in record["success_rate"]]
    return [distance < success_distance for distance in record["final_distance"]]


def worst_figure(record: dict) -> float:
    if "final_distance" in record:
        return max(record["final_distance"])
    return 1.0 - min(record["success_rate"])


def gps_command(*args: str) -> list[str]:
    return [sys.executable, "-m", "gps.cli", *args]


def last_line(stderr: str, exit_status: int) -> str:
    """What a failed run said last ('' for a run that succeeded); a killed run may have said nothing."""
    if not exit_status:
        return ""
    lines = stderr.strip().splitlines()
    return lines[-1] if lines else f"exit status {exit_status}, nothing on stderr"


def run_seed(seed: int, args: argparse.Namespace, out: Path) -> SeedResult:
    run_dir = out / f"seed{seed:03d}"
    command = gps_command("--quiet", "run", str(args.experiment), "--seed", str(seed), "--out", str(run_dir),
                          *(["--iterations", str(args.iterations)] if args.iterations else []),
                          *[item for override in args.set for item in ("--set", override)])
    started = time.perf_counter()
    process = subprocess.run(command, capture_output=True, text=True, cwd=ROOT, env=run_environment())
    result = SeedResult(seed=seed, exit_status=process.returncode, seconds=time.perf_counter() - started,
                        error=last_line(process.stderr, process.returncode))
    metrics = run_dir / "metrics.jsonl"
    records = [json.loads(line) for line in metrics.read_text().splitlines()] if metrics.is_file() else []
    result.iterations = len(records)
    for record in records:
        if result.first_solved is None and all(solved(record, args.success_distance)):
            result.first_solved = record["iteration"]
        result.warnings.extend(f"it{record['iteration']}: {w}" for w in record.get("warnings", []))
        result.max_eta = max(result.max_eta, max(record.get("eta", [float("nan")])), key=_nan_low)
    if records:
        result.training_minutes = sum(record["seconds"]["total"] for record in records) / 60
        result.final_worst = worst_figure(records[-1])
        result.solved_at_end = all(solved(records[-1], args.success_distance))
    if args.eval and result.exit_status == 0:
        result.eval_train = evaluate(run_dir, "train")
        result.eval_test = evaluate(run_dir, "test")
    return result


def evaluate(run_dir: Path, conditions: str) -> float | None:
    out = run_dir / f"eval_{conditions}.json"
    process = subprocess.run(gps_command("--quiet", "eval", str(run_dir), "--conditions", conditions,
                                         "--episodes", "3", "--out", str(out)), capture_output=True, text=True,
                             cwd=ROOT, env=run_environment())
    if process.returncode != 0:
        return None
    return float(json.loads(out.read_text())["overall"]["success_rate"])


def _nan_low(value: float) -> float:
    return float("-inf") if value != value else value


def run_environment() -> dict[str, str]:
    """A run's environment: headless EGL unless MUJOCO_GL is set, the repository on PYTHONPATH."""
    return {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
            "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}


def announced(result: SeedResult) -> SeedResult:
    """``result``, after printing one line for it: a long sweep shows each seed as it finishes."""
    evaluation = "" if result.eval_train is None and result.eval_test is None else (
        f", eval train {result.eval_train} test {result.eval_test}")
    print(f"seed {result.seed}: exit {result.exit_status}, {result.iterations} iterations, "
          f"{result.training_minutes:.1f} min of training{evaluation}", flush=True)
    return result


def print_report(results: list[SeedResult], args: argparse.Namespace) -> None:
    print(f"{'seed':>4} {'exit':>4} {'iters':>5} {'solved@':>7} {'end':>3} {'worst':>8} {'max eta':>9} {'secs':>6} {'train min':>9}"
          + ("  train  test" if args.eval else "") + "  warnings / error")
    for r in results:
        evaluation = ""
        if args.eval:
            evaluation = "  " + " ".join("  n/a" if v is None else f"{v:5.0%}" for v in (r.eval_train, r.eval_test))
        notes = r.error or (f"{len(r.warnings)}: {r.warnings[0]}" if r.warnings else "")
        solved_at = "-" if r.first_solved is None else str(r.first_solved)
        print(f"{r.seed:>4} {r.exit_status:>4} {r.iterations:>5} {solved_at:>7} {'yes' if r.solved_at_end else 'no':>3} {r.final_worst:>8.4f} "
              f"{r.max_eta:>9.3g} {r.seconds:>6.0f} {r.training_minutes:>9.1f}{evaluation}  {notes}")
    n = len(results)
    completed = sum(r.exit_status == 0 for r in results)
    solved_at_end = sum(r.solved_at_end for r in results)
    by = args.solved_by
    print(f"\n{completed}/{n} exit 0; {solved_at_end}/{n} solve every condition at the end "
          f"at the last iteration; {sum(r.first_solved is not None and r.first_solved <= by for r in results)}"
          f"/{n} solved by iteration {by}; {sum(bool(r.warnings) for r in results)}/{n} logged warnings")
    histogram = collections.Counter(r.first_solved for r in results)
    print("first solved iteration: " + ", ".join(
        f"{'never' if k is None else k}: {histogram[k]}" for k in sorted(histogram, key=lambda k: (k is None, k))))
    worst = sorted(r.final_worst for r in results)
    print(f"final worst figure: median {worst[n // 2]:.4f}, max {worst[-1]:.4f}")
    minutes = sorted(r.training_minutes for r in results)
    print(f"training minutes (sum of seconds.total): median {minutes[n // 2]:.1f}, max {minutes[-1]:.1f}")
    if args.eval:
        for name in ("eval_train", "eval_test"):
            values = [getattr(r, name) for r in results if getattr(r, name) is not None]
            if values:
                print(f"{name}: min {min(values):.0%}, median {sorted(values)[len(values) // 2]:.0%} over {len(values)} runs")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--experiment", type=Path, default=ROOT / "experiments" / "arm_reach")
    parser.add_argument("--seeds", type=parse_seeds, default=parse_seeds("0-29"))
    parser.add_argument("--iterations", type=int, default=15)
    parser.add_argument("--jobs", type=int, default=2, help="runs at a time (each run is single-threaded)")
    parser.add_argument("--out", type=Path, help="folder for the runs (default: a new temporary folder)")
    parser.add_argument("--eval", action="store_true", help="gps eval each run (train and test, 3 episodes)")
    parser.add_argument("--solved-by", type=int, default=8, help="report how many seeds are solved by this iteration")
    parser.add_argument("--success-distance", type=float, default=0.05)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="passed to gps run")
    args = parser.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="bench_seeds_"))
    out.mkdir(parents=True, exist_ok=True)
    print(f"{args.experiment} seeds {args.seeds[0]}..{args.seeds[-1]} ({len(args.seeds)}), "
          f"{args.iterations} iterations, runs under {out}", flush=True)
    with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        results = list(pool.map(lambda seed: announced(run_seed(seed, args, out)), args.seeds))
    print_report(results, args)
    return 0 if all(r.exit_status == 0 for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
