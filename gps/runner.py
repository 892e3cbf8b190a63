"""The training loop: sample, iterate the algorithm, record the iteration, hand it to the extras.

The run folder (:mod:`gps.run_folder`) owns what is written and how; this module owns the order
in which it happens. Each iteration's record goes to ``metrics.jsonl`` and its checkpoint is
saved; then the per-iteration extras (progress table, TensorBoard, checkpoint pruning, display,
plots) receive it, in that order.
"""

from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from gps.algorithms.base import Algorithm
from gps.errors import RunError, UserError
from gps.experiment import ExperimentConfig
from gps.io import non_finite_key
from gps.noise import make_noise
from gps.plots import plot_iteration
from gps.preflight import build_task_and_algorithm
from gps.progress import ProgressDisplay
from gps.progress_table import write_progress_csv
from gps.run_folder import RunFolder, read_run
from gps.samples import SampleBatch
from gps.sampling import IterationRollouts, LocalSampler, make_sampler
from gps.task import Task, condition_means
from gps.tensorboard_log import TENSORBOARD_DIR, TensorBoardLog
from gps.wandb_log import WandbLog
from gps.threads import single_threaded


def iteration_rng(seed: int, iteration: int, stream: int, condition: int) -> np.random.Generator:
    """The random stream of one (iteration, purpose, condition): resuming needs no RNG state."""
    return np.random.default_rng([seed, iteration, stream, condition])


@dataclass(frozen=True)
class Completed:
    """One completed iteration, as the per-iteration extras receive it: its metrics record (as
    written to ``metrics.jsonl``), its samples, one batch per condition, and the global policy's
    noiseless rollouts its ``policy_*`` figures came from, one batch per condition (None for an
    algorithm without a global policy)."""

    record: dict
    samples: list[SampleBatch]
    policy_samples: list[SampleBatch] | None = None


#: A per-iteration extra: called with each completed iteration, after its record and checkpoint are saved.
Extra = Callable[[Completed], None]


@dataclass
class Run:
    """A run folder with its config, task and algorithm."""

    folder: RunFolder
    config: ExperimentConfig
    task: Task
    algorithm: Algorithm
    display: ProgressDisplay
    rollouts: IterationRollouts | None = field(default=None, init=False)  # while training

    def noises(self, iteration: int, count: int) -> list[np.ndarray]:
        """The exploration noise of an iteration's rollouts, (N, T, dU) for each of ``count`` conditions,
        each from its own stream."""
        agent = self.task.agent
        return [make_noise(iteration_rng(self.config.seed, iteration, 0, condition), self.task.samples_per_condition,
                           agent.T, agent.dU, self.task.noise_smoothing) for condition in range(count)]

    def sample(self, state: Any, iteration: int) -> tuple[list[SampleBatch], dict[str, float]]:
        """The iteration's rollouts of the algorithm's sampling policies, N per condition, and the
        seconds the sampler measured that are not this process's wall time."""
        return self.rollouts.sample(self.algorithm.sampling_policies(state), iteration)

    def train(self, state: Any, start: int, stop: int, episodes_total: int, steps_total: int) -> None:
        """Run iterations ``start .. stop-1``, appending one metrics line per completed iteration.

        One sampler (:func:`gps.sampling.make_sampler`) runs the iterations' rollouts; with
        ``sampling.overlap`` the next iteration's are submitted ahead (:mod:`gps.sampling.ahead`,
        which also says what the ``sampling*`` seconds then mean), and the global policy's noiseless
        rollouts run in this process beside them. Every other phase, and ``total``, is wall time in
        this process.
        """
        announces = self.algorithm.announces_sampling
        sampler = make_sampler(self.config.sampling, self.task.agent, self.config.task, submits_early=announces)
        ahead = announces and self.config.sampling.overlap and sampler.runs_elsewhere
        here = LocalSampler(self.task.agent, self.config.sampling) if ahead else None
        self.rollouts = IterationRollouts(sampler, self.noises, (self.task.agent.T, self.task.agent.dU), ahead,
                                          here=here)
        with contextlib.ExitStack() as extras_held, contextlib.closing(sampler):
            extras = self.extras(extras_held)
            for iteration in range(start, stop):
                state, done = self._iteration(state, iteration, stop, episodes_total, steps_total)
                episodes_total, steps_total = done.record["episodes_total"], done.record["env_steps_total"]
                for extra in extras:
                    extra(done)
        self.rollouts = None

    def extras(self, held: contextlib.ExitStack) -> list[Extra]:
        """The per-iteration extras, in order; those holding resources are closed by ``held``."""
        extras: list[Extra] = [lambda done: write_progress_csv(self.folder.path, self.folder.metrics_file.name)]
        if self.config.tensorboard:
            tensorboard = held.enter_context(contextlib.closing(TensorBoardLog(self.folder.path / TENSORBOARD_DIR)))
            extras.append(lambda done: tensorboard(done.record))
        if self.config.wandb:
            wandb = held.enter_context(contextlib.closing(WandbLog(self.folder.path, self.folder.path.name,
                                                                   self.config.to_json())))
            extras.append(lambda done: wandb(done.record))
        extras.append(lambda done: self.folder.prune_checkpoints(done.record["iteration"]))
        extras.append(lambda done: self.display.iteration(done.record, self.task.metric_specs))
        extras.append(lambda done: plot_iteration(self.task, self.folder.records(), self.folder.plots_dir,
                                                  done.record["iteration"], done.samples, done.policy_samples))
        return extras

    def _iteration(self, state: Any, iteration: int, stop: int, episodes_total: int,
                   steps_total: int) -> tuple[Any, Completed]:
        """One iteration of :meth:`train`: the new state and the completed iteration (its record saved)."""
        started = time.perf_counter()
        with self.display.phase(f"iteration {iteration}: sampling"), single_threaded():
            samples, sampler_seconds = self.sample(state, iteration)
        seconds = {"sampling": time.perf_counter() - started, **sampler_seconds}
        kwargs = {}
        if self.rollouts.ahead and iteration + 1 < stop:
            kwargs["ready"] = lambda policies: self.rollouts.submit_ahead(policies, iteration + 1)
        # The control core works on many small matrices, where a second thread only adds
        # synchronisation (see gps.threads); the S-step sets its own torch threads.
        with self.display.phase(f"iteration {iteration}: {self.algorithm.phases}"), single_threaded():
            state, report = self.algorithm.iterate(state, samples, iteration, self.config.seed, **kwargs)
        seconds.update(report.seconds)
        policy_metrics, policy_samples = self._policy_metrics(state, iteration, seconds)
        record = {
            "iteration": iteration,
            "episodes_total": episodes_total + sum(batch.N for batch in samples),
            "env_steps_total": steps_total + sum(batch.N * batch.T for batch in samples),
            "cost": [float(c) for c in report.sample_cost],
            **condition_means(self.task, samples),  # the task's metrics and success_rate per condition
            **report.metrics,
            **policy_metrics,
        }
        bad = non_finite_key(record)
        if bad is not None:
            raise RunError(f"iteration {iteration} produced a non-finite {bad!r} (NaN or inf); "
                           "it was not recorded")
        clock = time.perf_counter()
        self.folder.save_checkpoint(self.algorithm, state, iteration)
        seconds["checkpoint"] = time.perf_counter() - clock
        seconds["total"] = time.perf_counter() - started
        record["seconds"] = {k: round(float(v), 4) for k, v in seconds.items()}
        self.folder.append_metrics(record)
        return state, Completed(record, samples, policy_samples)

    def _policy_metrics(self, state: Any, iteration: int,
                        seconds: dict[str, float]) -> tuple[dict, list[SampleBatch] | None]:
        """The global policy's noiseless figures and rollouts (:meth:`evaluate_policy`), ({}, None) for
        an algorithm without one; adds their ``policy_eval`` seconds to ``seconds``."""
        policy = self.algorithm.global_policy(state)
        if policy is None:
            return {}, None
        clock = time.perf_counter()
        with self.display.phase(f"iteration {iteration}: evaluating the global policy"), single_threaded():
            metrics, batches = self.evaluate_policy(policy)
        seconds["policy_eval"] = time.perf_counter() - clock
        return metrics, batches

    def evaluate_policy(self, policy) -> tuple[dict, list[SampleBatch]]:
        """Noiseless rollouts of the global policy, one per training condition, and their figures: per
        condition ``policy_<metric>`` for each of the task's metrics, ``policy_cost`` and
        ``policy_success_rate``."""
        agent = self.task.agent
        batches = self.rollouts.noiseless([policy] * agent.n_conditions)
        figures = condition_means(self.task, batches, prefix="policy_")
        success_rate = figures.pop("policy_success_rate")
        costs = [float(self.task.cost.evaluate(batch).l.sum()) for batch in batches]
        return {**figures, "policy_cost": costs, "policy_success_rate": success_rate}, batches


def build_run(run_dir: Path, config: ExperimentConfig, display: ProgressDisplay) -> Run:
    """The run of ``config`` in ``run_dir``, refusing (before anything is written) what cannot run here."""
    task, algorithm = build_task_and_algorithm(config)
    return Run(folder=RunFolder(Path(run_dir)), config=config, task=task, algorithm=algorithm, display=display)


def start_run(config: ExperimentConfig, run_dir: Path, overrides: list[str], exp_dir: Path,
              display: ProgressDisplay) -> Path:
    """Create ``run_dir`` and train ``config.iterations`` iterations from scratch.

    Raises:
        UserError: the folder is taken or cannot be created, or the config cannot run; nothing is written.
        RunError: training failed (a simulator blow-up, a full disk); the folder can be resumed.
        RunInterrupted: SIGINT or SIGTERM after the folder was written; it can be resumed.
    """
    folder = RunFolder(Path(run_dir))
    folder.check_new()
    run = build_run(folder.path, config, display)  # before creating anything, so bad config writes nothing
    state = run.algorithm.initial_state()
    with contextlib.ExitStack() as held:  # the folder's lock, until training ends
        folder.create(config, overrides, exp_dir, held)
        display.message(f"run folder: {folder.path}")
        display.message(f"task {config.task_name}, algorithm {config.algorithm_name}, seed {config.seed}, "
                        f"{config.iterations} iterations, {run.task.agent.n_conditions} conditions × "
                        f"{run.task.samples_per_condition} samples")
        with folder.training():
            run.train(state, 0, config.iterations, 0, 0)
    return folder.path


def resume_run(run_dir: Path, iterations: int | None, display: ProgressDisplay) -> Path:
    """Continue a run from its last completed iteration (from iteration 0 if none completed).

    Temporaries a killed run left are removed first; nothing else is changed before training. The
    folder's lock is held throughout: a run or resume still writing it makes this a ``UserError``.
    """
    folder = RunFolder(Path(run_dir))
    if not folder.path.is_dir():
        raise UserError(f"run folder {folder.path} does not exist")
    with folder.lock():
        config, last = read_run(folder.path)
        stop = iterations if iterations is not None else config.iterations
        run = build_run(folder.path, config, display)
        if last is None:
            state, start, episodes_total, steps_total = run.algorithm.initial_state(), 0, 0, 0
        else:
            state = folder.load_checkpoint(run.algorithm, last["iteration"])
            start, episodes_total, steps_total = last["iteration"] + 1, last["episodes_total"], last["env_steps_total"]
        if start >= stop:
            display.message(f"run {folder.path} already has {start} iterations (asked for {stop}); nothing to do"
                            if iterations is not None else
                            f"run {folder.path} already has {start} iterations, its target of {stop}; "
                            f"'gps resume {folder.path} --iterations N' trains it further")
            return folder.path
        folder.check_writable()
        folder.remove_temporaries()
        if stop != config.iterations:
            folder.set_target(stop)
        display.message(f"resuming {folder.path} at iteration {start} of {stop}" if start
                        else f"restarting {folder.path} at iteration 0 of {stop} (no iteration had completed)")
        with folder.training():
            run.train(state, start, stop, episodes_total, steps_total)
    return folder.path
