"""TrajOpt, PI² and PILQR on push_block at equal samples per iteration and the same seeds.

Runs ``gps run experiments/push_block{,_pi2,_pilqr} --seed S --set task.samples_per_condition=N``
(one process each, exactly what a user runs; ``--jobs`` at a time), reads their ``metrics.jsonl`` and
prints, per algorithm and seed, the success rate (mean over the training conditions of each
condition's ``success_rate``) and the mean cost (mean over conditions of the samples' mean total
cost) at the last iteration, the worst condition's final success rate, and the env steps
(``env_steps_total``) at which the mean success rate first reached ``--success`` (and stayed there
through the next iteration); then the same side by side, averaged over seeds (the env steps: their
median over the seeds that reached the level, and how many did). It plots both figures
against iteration and against env steps (``bench_pilqr.png`` under ``--out``; one line per
algorithm and seed) and writes the per-iteration curves to ``bench_pilqr.json`` there.

Usage:
    python benchmarks/bench_pilqr.py [--seeds 0,1] [--samples 10] [--iterations 15] [--jobs 2]
        [--algorithms traj_opt,pi2,pilqr] [--out DIR] [--set KEY=VALUE ...]
    python benchmarks/bench_pilqr.py --from DIR        # report on runs made before, no new runs
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
EXPERIMENTS = {"traj_opt": "experiments/push_block", "pi2": "experiments/push_block_pi2",
               "pilqr": "experiments/push_block_pilqr"}


@dataclass
class Curve:
    """One run's per-iteration figures."""

    algorithm: str
    seed: int
    iteration: np.ndarray
    env_steps: np.ndarray
    success: np.ndarray  # (I, M) per-condition success rates
    cost: np.ndarray  # (I, M) mean total cost per condition

    @property
    def mean_success(self) -> np.ndarray:
        return self.success.mean(axis=1)

    @property
    def mean_cost(self) -> np.ndarray:
        return self.cost.mean(axis=1)

    def steps_to(self, level: float) -> float:
        """Env steps at the first iteration whose mean success is ≥ level and stays so at the next
        (the last iteration counts alone); inf if never."""
        ok = self.mean_success >= level - 1e-12
        for i in range(len(ok)):
            if ok[i] and (i + 1 == len(ok) or ok[i + 1]):
                return float(self.env_steps[i])
        return float("inf")


def run_dir(out: Path, algorithm: str, seed: int) -> Path:
    return out / f"{algorithm}_seed{seed}"


def run(algorithm: str, seed: int, args: argparse.Namespace) -> tuple[str, int, int, float, str]:
    """``gps run`` of one algorithm and seed; (algorithm, seed, exit status, seconds, last stderr line)."""
    target = run_dir(args.out, algorithm, seed)
    command = [sys.executable, "-m", "gps.cli", "--quiet", "run", EXPERIMENTS[algorithm], "--seed", str(seed),
               "--out", str(target), "--iterations", str(args.iterations),
               "--set", f"task.samples_per_condition={args.samples}",
               *[item for override in args.set for item in ("--set", override)]]
    environment = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "OMP_NUM_THREADS": "1",
                   "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
                   "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    started = time.perf_counter()
    process = subprocess.run(command, capture_output=True, text=True, cwd=ROOT, env=environment)
    error = process.stderr.strip().splitlines()[-1] if process.returncode and process.stderr.strip() else ""
    return algorithm, seed, process.returncode, time.perf_counter() - started, error


def read_curve(path: Path, algorithm: str, seed: int) -> Curve | None:
    metrics = path / "metrics.jsonl"
    if not metrics.is_file():
        return None
    records = [json.loads(line) for line in metrics.read_text().splitlines()]
    if not records:
        return None
    return Curve(algorithm=algorithm, seed=seed, iteration=np.array([r["iteration"] for r in records]),
                 env_steps=np.array([r["env_steps_total"] for r in records]),
                 success=np.array([r["success_rate"] for r in records], dtype=float),
                 cost=np.array([r["cost"] for r in records], dtype=float))


def report(curves: list[Curve], level: float) -> None:
    print(f"{'algorithm':>10} {'seed':>4} {'iters':>5} {'steps/it':>8} {'success':>8} {'worst':>6} "
          f"{'mean cost':>10} {'steps to ' + format(level, '.0%'):>14}")
    for c in curves:
        samples = c.env_steps[0]
        print(f"{c.algorithm:>10} {c.seed:>4} {len(c.iteration):>5} {samples:>8} {c.mean_success[-1]:>8.2f} "
              f"{c.success[-1].min():>6.2f} {c.mean_cost[-1]:>10.2f} {c.steps_to(level):>14.0f}")
    print("\nover seeds (mean):")
    print(f"{'algorithm':>10} {'seeds':>5} {'success':>8} {'worst':>6} {'mean cost':>10} "
          f"{'steps to ' + format(level, '.0%') + ' (median, reached)':>30}  all conditions ≥ 0.8 at the end")
    for algorithm in dict.fromkeys(c.algorithm for c in curves):
        mine = [c for c in curves if c.algorithm == algorithm]
        steps = np.array([c.steps_to(level) for c in mine])
        reached = steps[np.isfinite(steps)]
        median = f"{np.median(reached):.0f}" if reached.size else "never"
        print(f"{algorithm:>10} {len(mine):>5} {np.mean([c.mean_success[-1] for c in mine]):>8.2f} "
              f"{np.mean([c.success[-1].min() for c in mine]):>6.2f} {np.mean([c.mean_cost[-1] for c in mine]):>10.2f} "
              f"{median + f' ({reached.size}/{len(mine)})':>30}  "
              f"{sum(bool((c.success[-1] >= 0.8).all()) for c in mine)}/{len(mine)}")


def plot(curves: list[Curve], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    colours = {"traj_opt": "tab:blue", "pi2": "tab:orange", "pilqr": "tab:green"}
    figure, axes = plt.subplots(2, 2, figsize=(11, 8))
    # One thin line per seed, and per algorithm a thick one: the mean over its seeds (over the
    # iterations every seed reached), the only lines the legend names.
    for algorithm in dict.fromkeys(c.algorithm for c in curves):
        mine = [c for c in curves if c.algorithm == algorithm]
        colour = colours.get(algorithm, "k")
        for c in mine:
            for column, x in enumerate((c.iteration, c.env_steps)):
                axes[0, column].plot(x, c.mean_success, color=colour, linewidth=0.8, alpha=0.35)
                axes[1, column].plot(x, c.mean_cost, color=colour, linewidth=0.8, alpha=0.35)
        length = min(len(c.iteration) for c in mine)
        success = np.mean([c.mean_success[:length] for c in mine], axis=0)
        cost = np.mean([c.mean_cost[:length] for c in mine], axis=0)
        label = f"{algorithm} (mean of {len(mine)} seed{'s' if len(mine) > 1 else ''})"
        for column, x in enumerate((mine[0].iteration[:length], mine[0].env_steps[:length])):
            axes[0, column].plot(x, success, color=colour, linewidth=2.2, label=label)
            axes[1, column].plot(x, cost, color=colour, linewidth=2.2, label=label)
    for column, name in enumerate(("iteration", "env steps")):
        axes[0, column].set_ylabel("success rate (mean over conditions)")
        axes[1, column].set_ylabel("mean total cost")
        axes[1, column].set_yscale("log")
        for row in range(2):
            axes[row, column].set_xlabel(name)
            axes[row, column].grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    figure.suptitle("push_block: TrajOpt, PI², PILQR at equal samples per iteration")
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="0,1", help="comma-separated seeds")
    parser.add_argument("--samples", type=int, default=10, help="samples per condition and iteration, all algorithms")
    parser.add_argument("--iterations", type=int, default=15)
    parser.add_argument("--algorithms", default="traj_opt,pi2,pilqr")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--success", type=float, default=0.8, help="success level of the env-steps column")
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--from", dest="source", type=Path, default=None, help="report on runs already in DIR")
    parser.add_argument("--set", action="append", default=[], help="an override for every run")
    args = parser.parse_args()
    algorithms = args.algorithms.split(",")
    unknown = [a for a in algorithms if a not in EXPERIMENTS]
    if unknown:
        parser.error(f"unknown algorithm {unknown[0]!r} (known: {', '.join(EXPERIMENTS)})")
    seeds = [int(s) for s in args.seeds.split(",")]
    if args.source is not None:
        args.out = args.source
    else:
        args.out = args.out or Path(tempfile.mkdtemp(prefix="bench_pilqr_"))
        args.out.mkdir(parents=True, exist_ok=True)
        jobs = [(a, s) for s in seeds for a in algorithms]
        with ThreadPoolExecutor(max_workers=args.jobs) as pool:
            for algorithm, seed, status, seconds, error in pool.map(lambda job: run(*job, args), jobs):
                print(f"{algorithm} seed {seed}: exit {status}, {seconds:.0f} s {error}", flush=True)
    curves = [c for a in algorithms for s in seeds if (c := read_curve(run_dir(args.out, a, s), a, s)) is not None]
    if not curves:
        print(f"no runs with metrics under {args.out}")
        return 1
    report(curves, args.success)
    plot(curves, args.out / "bench_pilqr.png")
    (args.out / "bench_pilqr.json").write_text(json.dumps(
        [{"algorithm": c.algorithm, "seed": c.seed, "iteration": c.iteration.tolist(),
          "env_steps": c.env_steps.tolist(), "success_rate": c.success.tolist(), "cost": c.cost.tolist()}
         for c in curves]))
    print(f"\nplot: {args.out / 'bench_pilqr.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
