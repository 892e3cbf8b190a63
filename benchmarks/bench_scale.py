"""arm_reach_mdgps_100 (100 conditions) on the local backend and on Ray: seconds per phase per iteration.

Runs the experiment twice,

    gps run EXPERIMENT --set sampling.backend=local --set sampling.threads=2
    gps run EXPERIMENT --set sampling.backend=ray --set sampling.workers=2

(Ray on a private loopback cluster, 127.0.0.1, without dashboard or usage statistics, unless
``RAY_ADDRESS`` names one), interleaved: iteration 0 of each (``gps run --iterations 1``), then
iteration 1 of each (``gps resume RUN --iterations 2``), and so on, so that the load of a shared
machine falls on both alike (``--sequential``: each run whole, one after the other). The commands
run in this one process (``gps.cli.main``), so the Ray workers start once, at the Ray run's first
iteration, as in a run of its own; the task's build and the checkpoint's reload that each resume
adds are outside the recorded per-iteration seconds. It prints for each the median over iterations
of every phase's seconds in ``metrics.jsonl`` (``seconds.sampling``, ``dynamics``, ``cost``, ``policy_fit``,
``cstep``, ``sstep``, ``policy_eval``, ``checkpoint``, ``total``), iteration 0 on its own (it
holds the cold mixture fits), the wall time, whether both runs recorded the same metrics (every key
but ``seconds``: the backends must not change a number), the machine's core count and its load
average before and after. ``--eval`` adds ``gps eval`` of the first run's global policy on the
training and on the held-out conditions. ``--runs DIR ...`` summarises finished runs instead of
training.

Usage: python benchmarks/bench_scale.py [--experiment experiments/arm_reach_mdgps_100]
       [--iterations N] [--out DIR] [--backends local ray] [--sequential] [--eval] [--runs RUN_DIR ...]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gps.cli import main as main_cli  # noqa: E402
from gps.experiment import load_experiment  # noqa: E402

BACKENDS = {
    "local": ["sampling.backend=local", "sampling.threads=2"],
    "ray": ["sampling.backend=ray", "sampling.workers=2"],
}


def gps(*args: str) -> None:
    """``gps ARGS`` in this process; a failure stops the benchmark."""
    status = main_cli(list(args))
    if status != 0:
        raise SystemExit(f"gps {' '.join(args)}: exit status {status}")


def read_metrics(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


def phase_medians(records: list[dict]) -> dict[str, float]:
    """Per phase, the median of its seconds over the iterations that recorded it."""
    names = dict.fromkeys(name for r in records for name in r["seconds"])
    return {name: statistics.median(r["seconds"][name] for r in records if name in r["seconds"]) for name in names}


def summarise(name: str, run_dir: Path, wall: float | None) -> list[dict]:
    records = read_metrics(run_dir)
    config = json.loads((run_dir / "config.json").read_text())
    conditions = len(config["task"]["agent"]["conditions"])
    trained = sum(r["seconds"]["total"] for r in records)
    wall_text = f", {wall:.0f} s wall with the process starts" if wall is not None else ""
    print(f"{name}: {len(records)} iterations, {conditions} conditions, {trained:.0f} s of iterations{wall_text} "
          f"({run_dir}; sampling {config['sampling']})")
    print("  median seconds per iteration: " + ", ".join(f"{k} {v:.2f}" for k, v in phase_medians(records).items()))
    print("  iteration 0: " + ", ".join(f"{k} {v:.2f}" for k, v in records[0]["seconds"].items()))
    last = records[-1]
    print(f"  last iteration: sample success {100 * statistics.fmean(last['success_rate']):.0f} %, "
          f"global policy success {100 * statistics.fmean(last['policy_success_rate']):.0f} % (training conditions)")
    return records


def without_seconds(records: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k != "seconds"} for r in records]


def evaluate(run_dir: Path) -> None:
    for conditions in ("train", "test"):
        gps("--quiet", "eval", str(run_dir), "--conditions", conditions)
        record = json.loads((run_dir / "eval.json").read_text())
        overall = record["overall"]
        print(f"  gps eval {run_dir} --conditions {conditions}: {100 * overall['success_rate']:.0f} % of "
              f"{len(record['per_condition'])} conditions × {record['episodes_per_condition']} episode(s), "
              f"mean final distance {overall['mean_final_distance']:.4f} m, max {overall['max_final_distance']:.4f} m")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--experiment", type=Path, default=ROOT / "experiments" / "arm_reach_mdgps_100")
    parser.add_argument("--iterations", type=int, default=None, help="default: the experiment's (10)")
    parser.add_argument("--out", type=Path, default=None, help="where the runs are written (default: a temporary folder)")
    parser.add_argument("--backends", nargs="+", choices=list(BACKENDS), default=list(BACKENDS))
    parser.add_argument("--sequential", action="store_true", help="each run whole, one after the other")
    parser.add_argument("--eval", action="store_true", help="gps eval the first run on train and test conditions")
    parser.add_argument("--runs", type=Path, nargs="+", default=None, help="summarise these finished runs instead")
    args = parser.parse_args()
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    print(f"cores: {os.cpu_count()}; load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    if args.runs:
        runs = [(run.name, run, None) for run in args.runs]
    else:
        out = args.out or Path(tempfile.mkdtemp(prefix="bench_scale_"))
        iterations = args.iterations or load_experiment(args.experiment)[0].iterations
        walls = dict.fromkeys(args.backends, 0.0)
        for stop in ([iterations] if args.sequential else range(1, iterations + 1)):
            for name in args.backends:
                run_dir = out / name
                started = time.perf_counter()
                if (run_dir / "metrics.jsonl").exists():
                    gps("--quiet", "resume", str(run_dir), "--iterations", str(stop))
                else:
                    sets = [arg for assignment in BACKENDS[name] for arg in ("--set", assignment)]
                    gps("--quiet", "run", str(args.experiment), "--out", str(run_dir), "--iterations", str(stop), *sets)
                walls[name] += time.perf_counter() - started
        runs = [(name, out / name, walls[name]) for name in args.backends]
    records = [summarise(name, run_dir, wall) for name, run_dir, wall in runs]
    if len(records) > 1:
        same = all(without_seconds(r) == without_seconds(records[0]) for r in records[1:])
        print(f"metrics (all keys but seconds) identical across the runs: {'yes' if same else 'NO'}")
    if args.eval:
        evaluate(runs[0][1])
    print(f"cores: {os.cpu_count()}; load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
