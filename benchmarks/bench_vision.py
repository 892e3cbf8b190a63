"""A vision experiment end to end: wall time, seconds per phase, and the image policy's success rates.

Runs ``gps run EXPERIMENT`` (default experiments/arm_reach_vision; also experiments/peg_insert_vision)
through the same runner, or reads a finished run folder given as RUN_DIR, and prints:
* per phase (sampling incl. rendering, dynamics, cost, policy_fit, cstep, sstep, policy_eval,
  total) the median and the summed seconds over the iterations, and the first iteration's S-step
  (which runs twice: catch-up and regular); with ``sampling.overlap`` (the default for MDGPS)
  ``sampling`` is only the wait for rollouts that ran in a worker process during the previous
  iteration's S-step, ``sampling_background`` (and ``rendering``, part of it) their time there,
  hidden in the other phases (so their share of the total is not a share of the wall time);
* the total training time (sum of the iterations' ``seconds.total``; and the wall time when it ran
  the experiment here);
* the last iteration's noiseless policy success per training condition, as the runner records it;
* the success rate (the task's own test: reach, final distance < 0.05 m; peg, tip within 1 cm of the
  hole's bottom) and the first task metric of ``gps eval`` on the training conditions
  (``--train-episodes``, default 2: later episodes start from perturbed joint angles) and on the
  held-out test conditions (``--test-episodes``, default 1);
* the machine load (``os.getloadavg``) before and after, since another job on a 2-core machine
  changes every figure;
* with ``--compare OTHER_RUN``: whether the two runs' metrics (all keys but ``seconds``) are
  identical, e.g. a run with ``--set sampling.overlap=false`` (``--set`` passes overrides).

The runner already keeps torch on one thread outside the S-step (``gps.threads``); with two, the
per-step policy rollouts of ``policy_eval`` and ``gps eval`` fight the software renderer's threads
and were ~9x slower on 2 cores.

Usage: python benchmarks/bench_vision.py [RUN_DIR] [--experiment DIR] [--seed 0] [--iterations N] [--out DIR]
                                        [--train-episodes 2] [--test-episodes 1] [--set KEY=VALUE ...]
                                        [--compare OTHER_RUN]
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gps.cli import main as gps_main  # noqa: E402
from benchmarks.runs import read_metrics, timed_run  # noqa: E402

PHASES = ("sampling", "sampling_background", "rendering", "dynamics", "cost", "policy_fit", "cstep", "sstep",
          "policy_eval", "checkpoint", "total")


def evaluate(run_dir: Path, conditions: str, episodes: int) -> dict:
    started = time.perf_counter()
    if gps_main(["--quiet", "eval", str(run_dir), "--conditions", conditions, "--episodes", str(episodes)]) != 0:
        raise SystemExit(f"gps eval {run_dir} --conditions {conditions} failed")
    record = json.loads((run_dir / "eval.json").read_text())
    record["eval_seconds"] = time.perf_counter() - started
    return record


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path, nargs="?", help="a finished run to read instead of training one")
    parser.add_argument("--experiment", type=Path, default=ROOT / "experiments" / "arm_reach_vision",
                        help="experiment folder to train (default: experiments/arm_reach_vision)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--iterations", type=int, default=None, help="default: the experiment's")
    parser.add_argument("--out", type=Path, default=None, help="run folder (default: a temporary one)")
    parser.add_argument("--train-episodes", type=int, default=2, help="gps eval episodes per training condition")
    parser.add_argument("--test-episodes", type=int, default=1, help="gps eval episodes per held-out condition")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="an override for the run, as gps run --set (e.g. sampling.overlap=false)")
    parser.add_argument("--compare", type=Path, default=None, metavar="OTHER_RUN",
                        help="a run folder whose metrics (all keys but seconds) must equal this run's")
    args = parser.parse_args()

    load_before = os.getloadavg()
    wall = None
    if args.run_dir is None:
        run_dir = args.out or Path(tempfile.mkdtemp(prefix="bench_vision_")) / f"seed{args.seed}"
        _, records, wall = timed_run(args.experiment, run_dir, args.seed, args.iterations, args.overrides)
    else:
        run_dir = args.run_dir
        records = read_metrics(run_dir)

    print(f"run {run_dir}: {len(records)} iterations")
    print(f"{'phase':<12} {'median s':>9} {'sum s':>9} {'share':>6}")
    total = sum(r["seconds"]["total"] for r in records)
    for phase in PHASES:
        values = [r["seconds"][phase] for r in records if phase in r["seconds"]]
        if values:
            print(f"{phase:<12} {statistics.median(values):9.2f} {sum(values):9.1f} {sum(values) / total:6.1%}")
    print(f"iteration 0 S-step (catch-up + regular): {records[0]['seconds'].get('sstep', float('nan')):.1f} s")
    print(f"training time (sum of seconds.total): {total:.1f} s = {total / 60:.1f} min"
          + (f"; wall {wall:.1f} s" if wall is not None else ""))
    last = records[-1]
    if "policy_success_rate" in last:
        rates = last["policy_success_rate"]
        print(f"last iteration: policy success on training conditions (noiseless, runner) "
              f"{sum(r == 1.0 for r in rates)}/{len(rates)}, policy_loss {last.get('policy_loss', float('nan')):.3f}")

    for conditions, episodes in (("train", args.train_episodes), ("test", args.test_episodes)):
        record = evaluate(run_dir, conditions, episodes)
        overall, metric = record["overall"], record["metrics"][0]
        name, unit = metric["name"], metric.get("unit", "")
        print(f"gps eval --conditions {conditions} --episodes {episodes}: success {overall['success_rate']:.1%} "
              f"of {overall['episodes']} episodes, mean {name} {overall[f'mean_{name}']:.4f} {unit}, "
              f"max {overall[f'max_{name}']:.4f} {unit} ({record['eval_seconds']:.1f} s)")
    if args.compare is not None:
        other = [json.loads(line) for line in (args.compare / "metrics.jsonl").read_text().splitlines()]
        same = [{k: v for k, v in r.items() if k != "seconds"} for r in records] == [
            {k: v for k, v in r.items() if k != "seconds"} for r in other]
        print(f"metrics (all keys but seconds) identical to {args.compare}: {'yes' if same else 'NO'}")
    load_after = os.getloadavg()
    print(f"load average (1, 5, 15 min) before {tuple(round(v, 2) for v in load_before)}, "
          f"after {tuple(round(v, 2) for v in load_after)} on {os.cpu_count()} cores")


if __name__ == "__main__":
    main()
