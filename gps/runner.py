"""The training loop: sample, iterate the algorithm, record metrics, checkpoint, plot."""

from __future__ import annotations

import datetime
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gps.algorithms import build_algorithm
from gps.algorithms.base import Algorithm
from gps.errors import UserError
from gps.experiment import ExperimentConfig, config_from_json
from gps.io import append_jsonl, atomic_write_json, load_json, read_jsonl
from gps.noise import make_noise
from gps.plots import plot_curves, plot_end_effector_paths
from gps.progress import ProgressDisplay
from gps.samples import SampleBatch
from gps.task import Task
from gps.threads import single_threaded

CONFIG_FILE = "config.json"
METRICS_FILE = "metrics.jsonl"
CHECKPOINT_DIR = "checkpoints"
ITERATION_FILE = "iteration.json"
SUCCESS_DISTANCE = 0.05  # metres
KEEP_CHECKPOINTS = 2  # the latest ones; resuming needs only the last (~4 MB per arm condition each)


def iteration_rng(seed: int, iteration: int, stream: int, condition: int) -> np.random.Generator:
    """The random stream of one (iteration, purpose, condition): resuming needs no RNG state."""
    return np.random.default_rng([seed, iteration, stream, condition])


def checkpoint_path(run_dir: Path, iteration: int) -> Path:
    return run_dir / CHECKPOINT_DIR / f"iteration_{iteration:04d}"


@dataclass
class Run:
    """A run folder with its config, task and algorithm."""

    run_dir: Path
    config: ExperimentConfig
    task: Task
    algorithm: Algorithm
    display: ProgressDisplay

    def sample(self, state: Any, iteration: int) -> list[SampleBatch]:
        """Roll out the algorithm's sampling policies, N per condition."""
        agent = self.task.agent
        policies = self.algorithm.sampling_policies(state)
        batches = []
        for condition, policy in enumerate(policies):
            rng = iteration_rng(self.config.seed, iteration, 0, condition)
            noise = make_noise(rng, self.task.samples_per_condition, agent.T, agent.dU, self.task.noise_smoothing)
            batches.append(agent.sample(policy, condition, noise))
        return batches

    def save_checkpoint(self, state: Any, iteration: int) -> None:
        """Write ``checkpoints/iteration_NNNN/`` atomically (build in a temporary folder, rename)."""
        final = checkpoint_path(self.run_dir, iteration)
        tmp = final.with_name(final.name + ".tmp")
        if tmp.exists():
            shutil.rmtree(tmp)
        tmp.mkdir(parents=True)
        self.algorithm.save_checkpoint(state, tmp)
        atomic_write_json(tmp / ITERATION_FILE, {"iteration": iteration})
        if final.exists():  # left by a crash after the checkpoint but before its metrics line
            shutil.rmtree(final)
        os.replace(tmp, final)

    def prune_checkpoints(self, iteration: int) -> None:
        """Delete checkpoints older than the latest ``KEEP_CHECKPOINTS`` completed iterations."""
        for old in (self.run_dir / CHECKPOINT_DIR).glob("iteration_*"):
            suffix = old.name.removeprefix("iteration_")
            if suffix.isdigit() and int(suffix) <= iteration - KEEP_CHECKPOINTS:
                shutil.rmtree(old, ignore_errors=True)

    def load_checkpoint(self, iteration: int) -> Any:
        path = checkpoint_path(self.run_dir, iteration)
        if not path.is_dir():
            raise UserError(f"checkpoint for iteration {iteration} is missing ({path})")
        marker = load_json(path / ITERATION_FILE, "checkpoint marker")
        if not isinstance(marker, dict) or marker.get("iteration") != iteration:
            raise UserError(f"checkpoint {path} does not hold iteration {iteration}")
        return self.algorithm.load_checkpoint(path)

    def train(self, state: Any, start: int, stop: int, episodes_total: int, steps_total: int) -> None:
        """Run iterations ``start .. stop-1``, appending one metrics line per completed iteration."""
        for iteration in range(start, stop):
            started = time.perf_counter()
            rendering_before = getattr(self.task.agent, "rendering_seconds", None)
            with self.display.phase(f"iteration {iteration}: sampling"), single_threaded():
                samples = self.sample(state, iteration)
            sampling_seconds = time.perf_counter() - started
            # The control core works on many small matrices, where a second thread only adds
            # synchronisation (see gps.threads); the S-step sets its own torch threads.
            with self.display.phase(f"iteration {iteration}: dynamics, C-step, S-step"), single_threaded():
                state, report = self.algorithm.iterate(state, samples, iteration, self.config.seed)
            episodes_total += sum(batch.N for batch in samples)
            steps_total += sum(batch.N * batch.T for batch in samples)
            final_distance = [float(self.task.final_distance(batch).mean()) for batch in samples]
            seconds = {"sampling": sampling_seconds, **report.seconds}
            if rendering_before is not None and self.task.agent.rendering_seconds > rendering_before:
                # part of "sampling": the camera images of the rollouts
                seconds = {"sampling": sampling_seconds,
                           "rendering": self.task.agent.rendering_seconds - rendering_before, **report.seconds}
            policy_metrics = {}
            global_policy = getattr(self.algorithm, "global_policy", lambda state: None)(state)
            if global_policy is not None:
                clock = time.perf_counter()
                with self.display.phase(f"iteration {iteration}: evaluating the global policy"), single_threaded():
                    policy_metrics = self.evaluate_policy(global_policy)
                seconds["policy_eval"] = time.perf_counter() - clock
            record = {
                "iteration": iteration,
                "episodes_total": episodes_total,
                "env_steps_total": steps_total,
                "cost": [float(c) for c in report.sample_cost],
                "final_distance": final_distance,
                **report.metrics,
                **policy_metrics,
            }
            self.save_checkpoint(state, iteration)
            seconds["total"] = time.perf_counter() - started
            record["seconds"] = {k: round(float(v), 4) for k, v in seconds.items()}
            append_jsonl(self.run_dir / METRICS_FILE, record)
            self.prune_checkpoints(iteration)
            self.display.iteration(record)
            self.write_plots(samples, iteration)

    def evaluate_policy(self, policy) -> dict:
        """Noiseless rollouts of the global policy, one per training condition."""
        agent = self.task.agent
        distances, costs = [], []
        for condition in range(agent.n_conditions):
            batch = agent.sample(policy, condition, np.zeros((1, agent.T, agent.dU)))
            distances.append(float(self.task.final_distance(batch)[0]))
            costs.append(float(self.task.cost.evaluate(batch).l.sum()))
        return {"policy_final_distance": distances, "policy_cost": costs}

    def write_plots(self, samples: list[SampleBatch], iteration: int) -> None:
        plots_dir = self.run_dir / "plots"
        plot_curves(read_jsonl(self.run_dir / METRICS_FILE), plots_dir, SUCCESS_DISTANCE)
        paths = [self.task.end_effector_path(batch, m) for m, batch in enumerate(samples)]
        targets = [self.task.target(m) for m in range(len(samples))]
        plot_end_effector_paths(paths, targets, plots_dir, iteration)


def _build(run_dir: Path, config: ExperimentConfig, display: ProgressDisplay) -> Run:
    try:
        task = config.task.build()
    except (ValueError, TypeError) as error:
        raise UserError(f"task {config.task_name!r}: {error}") from None
    algorithm = build_algorithm(config.algorithm_name, config.algorithm, task)
    return Run(run_dir=run_dir, config=config, task=task, algorithm=algorithm, display=display)


def default_run_dir(exp_dir: Path, seed: int) -> Path:
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    base = Path(exp_dir) / "runs" / f"{stamp}-seed{seed}"
    candidate, suffix = base, 1
    while candidate.exists():
        candidate = base.with_name(f"{base.name}-{suffix}")
        suffix += 1
    return candidate


def start_run(config: ExperimentConfig, run_dir: Path, overrides: list[str], exp_dir: Path,
              display: ProgressDisplay) -> Path:
    """Create ``run_dir`` and train ``config.iterations`` iterations from scratch."""
    run_dir = Path(run_dir)
    if run_dir.exists() and (not run_dir.is_dir() or any(run_dir.iterdir())):
        raise UserError(f"run folder {run_dir} already exists and is not empty; use 'gps resume {run_dir}' "
                        "to continue it or choose another --out")
    run = _build(run_dir, config, display)  # before creating anything, so bad config writes nothing
    state = run.algorithm.initial_state()
    run_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_json(run_dir / CONFIG_FILE, {**config.to_json(), "overrides": overrides,
                                              "experiment": str(Path(exp_dir))})
    display.message(f"run folder: {run_dir}")
    display.message(f"task {config.task_name}, algorithm {config.algorithm_name}, seed {config.seed}, "
                    f"{config.iterations} iterations, {run.task.agent.n_conditions} conditions × "
                    f"{run.task.samples_per_condition} samples")
    run.train(state, 0, config.iterations, 0, 0)
    return run_dir


def read_run(run_dir: Path) -> tuple[ExperimentConfig, dict]:
    """A run folder's saved config and its last ``metrics.jsonl`` record (the last completed iteration)."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise UserError(f"run folder {run_dir} does not exist")
    saved = load_json(run_dir / CONFIG_FILE, "run config")
    if not isinstance(saved, dict):
        raise UserError(f"run config {run_dir / CONFIG_FILE} is malformed")
    config = config_from_json(saved)
    records = read_jsonl(run_dir / METRICS_FILE)
    if not records:
        raise UserError(f"run {run_dir} has no completed iteration ({METRICS_FILE} is empty)")
    last = records[-1]
    if not isinstance(last, dict) or not isinstance(last.get("iteration"), int):
        raise UserError(f"{run_dir / METRICS_FILE}: last line has no iteration number")
    return config, last


def resume_run(run_dir: Path, iterations: int | None, display: ProgressDisplay) -> Path:
    """Continue a run from its last completed iteration."""
    run_dir = Path(run_dir)
    config, last = read_run(run_dir)
    stop = iterations if iterations is not None else config.iterations
    run = _build(run_dir, config, display)
    state = run.load_checkpoint(last["iteration"])
    start = last["iteration"] + 1
    if start >= stop:
        display.message(f"run {run_dir} already has {start} iterations (asked for {stop}); nothing to do")
        return run_dir
    display.message(f"resuming {run_dir} at iteration {start} of {stop}")
    run.train(state, start, stop, int(last["episodes_total"]), int(last["env_steps_total"]))
    return run_dir
