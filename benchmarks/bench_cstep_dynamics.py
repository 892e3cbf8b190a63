"""Time the η search and the dynamics-prior update and fit on a real arm_reach iteration.

Loads the iteration-2 checkpoint of an ``arm_reach`` run (4 conditions, T=100, dX=32, dU=7), samples
iteration 3 exactly as the runner does, and times, with one BLAS thread, on exactly the inputs that
iteration sees:

* the dynamics phase: the 4 priors' updates with the new samples and the 4 checked dynamics fits
  (``DynamicsFitter.fit``, what ``TrajOpt.iterate`` runs first);
* the η search: the C-step's ``KLConstrainedLQR.solve`` for the 4 conditions, with the targets, η warm
  start, reference controllers, models and costs that ``TrajOpt.iterate`` hands it.

Prints medians over ``--repeats`` repeats (and the minima, and the median CPU time of the process), the
passes of the search, and the machine's core count and load (the machine may be shared: compare medians
from one run).

    MUJOCO_GL=egl .venv/bin/python benchmarks/bench_cstep_dynamics.py [--run RUN_DIR] [--repeats 9]

Without ``--run`` it first trains ``experiments/arm_reach`` for 3 iterations (seed 0) into a temporary
folder (about 10 s).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

if __package__ in (None, ""):  # run as a script: make the repository root importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gps.algorithms import build_algorithm  # noqa: E402
from gps.progress import ProgressDisplay  # noqa: E402
from gps.run_folder import RunFolder, checkpoint_path, read_run  # noqa: E402
from gps.runner import Run  # noqa: E402
from gps.sampling import LocalSampler  # noqa: E402
from gps.traj_opt import KLConstrainedLQR  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CHECKPOINT = 2  # the state after iteration 2; iteration 3 is the one timed


RECORDED_SOLVES: list = []


@dataclasses.dataclass(frozen=True)
class RecordingLQR(KLConstrainedLQR):
    """The algorithm's solver, which also records the arguments of each solve (in RECORDED_SOLVES)."""

    def solve(self, *args, **kwargs):
        RECORDED_SOLVES.append((args, kwargs))
        return super().solve(*args, **kwargs)


def train_run(folder: Path) -> Path:
    """Train arm_reach (seed 0) for CHECKPOINT + 1 iterations into ``folder``."""
    subprocess.run([sys.executable, "-m", "gps.cli", "--quiet", "run", str(ROOT / "experiments" / "arm_reach"),
                    "--seed", "0", "--iterations", str(CHECKPOINT + 1), "--out", str(folder)],
                   check=True, cwd=ROOT, env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")})
    return folder


def iteration_inputs(run_dir: Path):
    """The algorithm, its checkpointed state, iteration CHECKPOINT + 1's samples and the C-step's arguments."""
    config, _ = read_run(run_dir)
    task = config.task.build()
    algorithm = build_algorithm(config.algorithm_name, config.algorithm, task)
    state = algorithm.load_checkpoint(checkpoint_path(run_dir, CHECKPOINT))
    iteration = CHECKPOINT + 1
    run = Run(folder=RunFolder(run_dir), config=config, task=task, algorithm=algorithm,
              display=ProgressDisplay(quiet=True))
    policies = algorithm.sampling_policies(state)
    with LocalSampler(task.agent, config.sampling) as sampler:  # the samples any backend gives
        samples = sampler.sample(policies, list(range(len(policies))), run.noises(iteration, len(policies)))
    lqr = algorithm.config.local.lqr
    recorder = RecordingLQR(**{f.name: getattr(lqr, f.name) for f in dataclasses.fields(KLConstrainedLQR)})
    local = dataclasses.replace(algorithm.config.local, lqr=recorder)
    algorithm.config = dataclasses.replace(algorithm.config, local=local)
    algorithm.local.config = local
    RECORDED_SOLVES.clear()
    algorithm.iterate(state, samples, iteration, config.seed)
    (cstep_args, cstep_kwargs), = RECORDED_SOLVES
    return algorithm, state, samples, iteration, config.seed, cstep_args, cstep_kwargs, lqr


def timed(fn, repeats: int) -> tuple[float, float, float]:
    """Median and minimum wall-clock seconds, and median CPU seconds of this process, of ``repeats`` calls
    of ``fn`` (after one warm-up call). On a shared machine the CPU time is the steadier figure: it leaves
    out the time the process waited for a core (not the slowdown of sharing caches and cores)."""
    fn()
    wall, cpu = [], []
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    return float(np.median(wall)), float(np.min(wall)), float(np.median(cpu))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, help="an arm_reach run folder holding the iteration-2 checkpoint")
    parser.add_argument("--repeats", type=int, default=9, help="timed repeats (medians need at least 7)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        run_dir = args.run if args.run is not None else train_run(Path(scratch) / "arm_reach")
        with threadpool_limits(limits=1):
            report(run_dir, args.repeats)


def report(run_dir: Path, repeats: int) -> None:
    algorithm, state, samples, iteration, seed, cstep_args, cstep_kwargs, lqr = iteration_inputs(run_dir)
    fitter = algorithm.local.fitter
    controllers = state.local.controllers
    M = len(samples)

    def dynamics():
        return fitter.fit(state.local.priors, samples, seed, iteration, controllers)

    def cstep():
        return lqr.solve(*cstep_args, **cstep_kwargs)

    result = cstep()
    fit = dynamics()
    t_dyn, t_dyn_min, t_dyn_cpu = timed(dynamics, repeats)
    t_cstep, t_cstep_min, t_cstep_cpu = timed(cstep, repeats)
    load = os.getloadavg()
    print(f"run {run_dir}, checkpoint {CHECKPOINT}, iteration {iteration}: {M} conditions, "
          f"T={samples[0].T}, dX={samples[0].X.shape[2]}, dU={samples[0].U.shape[2]}, "
          f"{samples[0].N} samples per condition")
    print(f"cores {os.cpu_count()}, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}, BLAS threads 1, "
          f"{repeats} repeats")
    print(f"dynamics prior update + fit ({M} conditions): median {t_dyn * 1e3:7.1f} ms  (min {t_dyn_min * 1e3:7.1f} ms,"
          f" CPU median {t_dyn_cpu * 1e3:7.1f} ms)  ridge {fit.regularization.tolist()}")
    print(f"eta search ({M} conditions):                median {t_cstep * 1e3:7.1f} ms  (min {t_cstep_min * 1e3:7.1f} ms,"
          f" CPU median {t_cstep_cpu * 1e3:7.1f} ms)  batched passes {result.batched_passes}, per condition "
          f"{result.backward_passes.tolist()}")
    print(f"  eta {np.array2string(result.eta, precision=4)}, kl {np.array2string(result.kl, precision=4)}")


if __name__ == "__main__":
    main()
