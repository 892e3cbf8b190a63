"""The training loop: sample, iterate the algorithm, record metrics, checkpoint, plot.

A run folder is always recoverable: everything a run writes is atomic, a failure or an
interrupt (SIGINT, SIGTERM) removes the temporaries it leaves, and ``gps resume`` continues
from the last completed iteration — or starts iteration 0 again if none completed.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import math
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

from gps.algorithms import build_algorithm
from gps.algorithms.base import Algorithm
from gps.background_sampling import BackgroundSampler
from gps.errors import RunError, RunInterrupted, UserError, deferred_interrupts, describe_os_error, interrupt_signal
from gps.experiment import ExperimentConfig, config_from_json
from gps.io import append_jsonl, atomic_write_json, check_writable, is_temporary, load_json, read_jsonl
from gps.io import remove_temporaries
from gps.noise import make_noise
from gps.plots import plot_curves, plot_task_paths
from gps.progress import ProgressDisplay
from gps.progress_table import write_progress_csv
from gps.tensorboard_log import TENSORBOARD_DIR, TensorBoardLog, require_tensorboard
from gps.run_lock import run_folder_lock
from gps.samples import SampleBatch
from gps.sampling import sample_conditions
from gps.task import PlotsPaths, Task, TimesRendering, condition_means
from gps.threads import single_threaded

CONFIG_FILE = "config.json"
METRICS_FILE = "metrics.jsonl"
CHECKPOINT_DIR = "checkpoints"
ITERATION_FILE = "iteration.json"
KEEP_CHECKPOINTS = 2  # the latest ones; resuming needs only the last (~4 MB per arm condition each)
MIN_STEPS = 2  # the dynamics are fitted on (x_t, u_t, x_{t+1}): an episode needs two steps at least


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
        policies = self.algorithm.sampling_policies(state)
        return sample_conditions(self.task.agent, policies, list(range(len(policies))),
                                 self.noises(iteration, len(policies)), self.config.sampling, self.config.task)

    def noises(self, iteration: int, count: int) -> list[np.ndarray]:
        """The exploration noise of an iteration's rollouts, (N, T, dU) for each of ``count`` conditions,
        each from its own stream."""
        agent = self.task.agent
        return [make_noise(iteration_rng(self.config.seed, iteration, 0, condition), self.task.samples_per_condition,
                           agent.T, agent.dU, self.task.noise_smoothing) for condition in range(count)]

    def overlaps_sampling(self) -> bool:
        """Whether the next iteration's rollouts may run while an iteration finishes (``sampling.overlap``)."""
        sampling = self.config.sampling
        return sampling.overlap and sampling.backend == "local" and getattr(self.algorithm, "announces_sampling", False)

    def save_checkpoint(self, state: Any, iteration: int) -> None:
        """Write ``checkpoints/iteration_NNNN/`` atomically (build in a temporary folder, rename)."""
        final = checkpoint_path(self.run_dir, iteration)
        tmp = final.with_name(final.name + ".tmp")
        if tmp.exists():
            shutil.rmtree(tmp)
        try:
            tmp.mkdir(parents=True)
            self.algorithm.save_checkpoint(state, tmp)
            atomic_write_json(tmp / ITERATION_FILE, {"iteration": iteration})
            if final.exists():  # left by a crash after the checkpoint but before its metrics line
                shutil.rmtree(final)
            os.replace(tmp, final)
        except BaseException:  # a full disk or an interrupt: no partial checkpoint folder stays
            shutil.rmtree(tmp, ignore_errors=True)
            raise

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
        """Run iterations ``start .. stop-1``, appending one metrics line per completed iteration.

        With ``sampling.overlap`` and an algorithm that announces its next sampling policies early
        (``announces_sampling``), iteration i + 1's rollouts run in a worker process
        (:mod:`gps.background_sampling`) while iteration i finishes (its S-step, policy evaluation and
        checkpoint); the samples and every metric are the same as without. The per-phase seconds are
        then: ``sampling``, what iteration i + 1 still waited for its samples (0 if they were ready);
        ``sampling_background``, the worker's wall time for them (hidden in iteration i's phases,
        mostly ``sstep``, which it slows where cores are short); ``rendering``, the worker's part of
        that for camera images. Every other phase, and ``total``, is wall time in this process, so the
        iterations' ``total`` still add up to the run's time.
        """
        background = BackgroundSampler(self.config.task, self.config.sampling) if self.overlaps_sampling() else None
        prefetched: list[list] = []  # the policies the background rollouts of the next iteration follow
        tensorboard = TensorBoardLog(self.run_dir / TENSORBOARD_DIR) if self.config.tensorboard else None
        # What each completed iteration's record goes to besides metrics.jsonl.
        recorders = [lambda record: write_progress_csv(self.run_dir, METRICS_FILE)]
        recorders += [tensorboard] if tensorboard is not None else []
        try:
            for iteration in range(start, stop):
                state, episodes_total, steps_total = self._iteration(state, iteration, stop, episodes_total,
                                                                     steps_total, background, prefetched, recorders)
        finally:
            if background is not None:
                background.close()
            if tensorboard is not None:
                tensorboard.close()

    def _iteration(self, state: Any, iteration: int, stop: int, episodes_total: int, steps_total: int,
                   background: BackgroundSampler | None, prefetched: list[list],
                   recorders: list[Callable[[dict], None]]) -> tuple[Any, int, int]:
        """One iteration of :meth:`train`; returns the new state and totals."""
        started = time.perf_counter()
        timed = isinstance(self.task.agent, TimesRendering)
        rendering_before = self.task.agent.rendering_seconds if timed else 0.0
        samples, background_seconds = None, {}
        with self.display.phase(f"iteration {iteration}: sampling"), single_threaded():
            if prefetched:
                if _same_policies(prefetched.pop(), self.algorithm.sampling_policies(state)):
                    samples, background_seconds = background.result()
                else:  # changed after they were announced: discard those rollouts, sample the state's
                    with contextlib.suppress(Exception):
                        background.result()
            if samples is None:
                samples = self.sample(state, iteration)
        sampling_seconds = time.perf_counter() - started
        ready = None
        if background is not None and iteration + 1 < stop:
            def ready(policies: list) -> None:
                background.submit(policies, list(range(len(policies))), self.noises(iteration + 1, len(policies)))
                prefetched.append(list(policies))
        # The control core works on many small matrices, where a second thread only adds
        # synchronisation (see gps.threads); the S-step sets its own torch threads.
        with self.display.phase(f"iteration {iteration}: {self.algorithm.phases}"), single_threaded():
            if ready is None:
                state, report = self.algorithm.iterate(state, samples, iteration, self.config.seed)
            else:
                state, report = self.algorithm.iterate(state, samples, iteration, self.config.seed, ready=ready)
        episodes_total += sum(batch.N for batch in samples)
        steps_total += sum(batch.N * batch.T for batch in samples)
        figures = condition_means(self.task, samples)  # the task's metrics and success_rate per condition
        seconds = {"sampling": sampling_seconds}
        if background_seconds:  # the rollouts ran in the worker during the last iteration
            seconds["sampling_background"] = background_seconds["sampling_background"]
            if background_seconds["rendering"] > 0:
                seconds["rendering"] = background_seconds["rendering"]  # part of sampling_background
        elif timed and self.task.agent.rendering_seconds > rendering_before:
            # part of "sampling": the camera images of the rollouts
            seconds["rendering"] = self.task.agent.rendering_seconds - rendering_before
        seconds.update(report.seconds)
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
            **figures,
            **report.metrics,
            **policy_metrics,
        }
        bad = _non_finite_key(record)
        if bad is not None:
            raise RunError(f"iteration {iteration} produced a non-finite {bad!r} (NaN or inf); "
                           "it was not recorded")
        clock = time.perf_counter()
        self.save_checkpoint(state, iteration)
        seconds["checkpoint"] = time.perf_counter() - clock
        seconds["total"] = time.perf_counter() - started
        record["seconds"] = {k: round(float(v), 4) for k, v in seconds.items()}
        append_jsonl(self.run_dir / METRICS_FILE, record)
        for recorder in recorders:
            recorder(record)
        self.prune_checkpoints(iteration)
        self.display.iteration(record, self.task.metric_specs)
        with deferred_interrupts():  # the first call imports matplotlib's extension modules
            self.write_plots(samples, iteration)
        return state, episodes_total, steps_total

    def evaluate_policy(self, policy) -> dict:
        """Noiseless rollouts of the global policy, one per training condition: per condition
        ``policy_<metric>`` for each of the task's metrics, ``policy_cost`` and ``policy_success_rate``."""
        agent = self.task.agent
        batches = sample_conditions(agent, [policy] * agent.n_conditions, list(range(agent.n_conditions)),
                                    [np.zeros((1, agent.T, agent.dU))] * agent.n_conditions, self.config.sampling,
                                    self.config.task)
        figures = condition_means(self.task, batches, prefix="policy_")
        success_rate = figures.pop("policy_success_rate")
        costs = [float(self.task.cost.evaluate(batch).l.sum()) for batch in batches]
        return {**figures, "policy_cost": costs, "policy_success_rate": success_rate}

    def write_plots(self, samples: list[SampleBatch], iteration: int) -> None:
        plots_dir = self.run_dir / "plots"
        plot_curves(read_jsonl(self.run_dir / METRICS_FILE), plots_dir, self.task.metric_specs)
        if isinstance(self.task, PlotsPaths):
            paths = [self.task.plotted_paths(batch, m) for m, batch in enumerate(samples)]
            goals = [self.task.plotted_goal(m) for m in range(len(samples))]
            plot_task_paths(paths, goals, plots_dir, iteration, self.task.path_label)


def _same_policies(announced: list, policies: list) -> bool:
    """Whether the policies announced for the background rollouts are those the state samples."""
    return len(announced) == len(policies) and all(a is b for a, b in zip(announced, policies))


def _non_finite_key(record: dict) -> str | None:
    """The first metric of ``record`` holding NaN or inf (which JSON cannot hold), or None."""
    for key, value in record.items():
        values = value if isinstance(value, (list, tuple)) else [value]
        if any(isinstance(v, float) and not math.isfinite(v) for v in values):
            return key
    return None


def _check_devices(config: Any, where: str) -> None:
    """Every ``device`` field in the config tree names a torch device this machine has."""
    for f in dataclasses.fields(config):
        value, label = getattr(config, f.name), f"{where}.{f.name}"
        if f.name == "device" and isinstance(value, str) and value != "cpu":
            import torch

            from gps.policy_opt import resolve_device

            try:
                resolve_device(value)
            except ValueError as error:
                raise UserError(f"{label}: {error}") from None
            index = value.partition(":")[2]
            if index.isdecimal() and int(index) >= torch.cuda.device_count():
                raise UserError(f"{label}: {value!r} asks for a CUDA device this machine does not have "
                                f"({torch.cuda.device_count()} found)")
        for item in value if isinstance(value, tuple) else (value,):
            if dataclasses.is_dataclass(item) and not isinstance(item, type):
                _check_devices(item, label)


def _build(run_dir: Path, config: ExperimentConfig, display: ProgressDisplay) -> Run:
    """The run's task and algorithm, refusing (before anything is written) what cannot run here."""
    with deferred_interrupts():  # building imports extension modules lazily (pinocchio, dm_control, torch)
        return _build_now(run_dir, config, display)


def _build_now(run_dir: Path, config: ExperimentConfig, display: ProgressDisplay) -> Run:
    try:
        task = config.task.build()
    except (ValueError, TypeError) as error:
        raise UserError(f"task {config.task_name!r}: {error}") from None
    if task.agent.T < MIN_STEPS:
        raise UserError(f"task {config.task_name!r}: episodes of T={task.agent.T} step(s) are too short to "
                        f"run; fitting dynamics needs T >= {MIN_STEPS}")
    _check_devices(config.algorithm, "algorithm")
    if config.tensorboard:  # refused before the run folder is written
        require_tensorboard()
    if config.sampling.backend == "ray":  # refused before the run folder is written
        from gps.ray_sampling import require_ray

        require_ray()
    algorithm = build_algorithm(config.algorithm_name, config.algorithm, task)
    return Run(run_dir=run_dir, config=config, task=task, algorithm=algorithm, display=display)


def completed_iterations(run_dir: Path) -> int:
    """The number of iterations on record in ``RUN_DIR/metrics.jsonl`` (0 if it is missing or unreadable)."""
    try:
        return len(read_jsonl(Path(run_dir) / METRICS_FILE))
    except (UserError, OSError, UnicodeDecodeError):
        return 0


def default_run_dir(exp_dir: Path, seed: int) -> Path:
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    base = Path(exp_dir) / "runs" / f"{stamp}-seed{seed}"
    candidate, suffix = base, 1
    while candidate.exists():
        candidate = base.with_name(f"{base.name}-{suffix}")
        suffix += 1
    return candidate


def _check_new_run_dir(run_dir: Path) -> None:
    """``run_dir`` is free for a new run: absent, or empty but for temporaries a killed run left."""
    if run_dir.exists() and not run_dir.is_dir():
        raise UserError(f"run folder {run_dir} exists and is not a folder; choose another --out")
    if run_dir.is_dir():
        try:
            contents = [child for child in run_dir.iterdir() if not is_temporary(child.name)]
        except OSError as error:
            raise UserError(f"cannot read run folder {describe_os_error(error)}") from None
        if contents:
            raise UserError(f"run folder {run_dir} already exists and is not empty; use 'gps resume {run_dir}' "
                            "to continue it or choose another --out")


@contextlib.contextmanager
def _creating(run_dir: Path, held: contextlib.ExitStack) -> Iterator[None]:
    """Create ``run_dir`` and take its lock into ``held`` (it outlives the block); if the block fails
    or is interrupted, remove everything it created.

    Another process holding the folder, or having filled it since :func:`_check_new_run_dir`, is a
    ``UserError`` that removes nothing. An OS error (a read-only folder, a path under a file or under
    ``/proc``, a full disk) becomes a ``UserError`` naming the path.
    """
    existed = run_dir.is_dir()
    created = run_dir  # the outermost folder this creates
    while not created.parent.exists() and created.parent != created:
        created = created.parent

    def remove_what_was_created() -> None:
        if not existed:
            shutil.rmtree(created, ignore_errors=True)
        elif run_dir.is_dir():  # it was empty: empty it again
            for child in run_dir.iterdir():
                if child.is_dir() and not child.is_symlink():
                    shutil.rmtree(child, ignore_errors=True)
                else:
                    child.unlink(missing_ok=True)

    def as_user_error(error: OSError) -> UserError:
        reason = (error.strerror or str(error)) if error.filename == str(run_dir) else describe_os_error(error)
        return UserError(f"cannot create run folder {run_dir}: {reason}")

    try:
        run_dir.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        remove_what_was_created()
        raise as_user_error(error) from None
    # Another process may have created the folder too: whatever is in it now is not this one's to remove.
    held.enter_context(run_folder_lock(run_dir))
    _check_new_run_dir(run_dir)
    try:
        remove_temporaries(run_dir)
        yield
    except BaseException as error:
        remove_what_was_created()
        if isinstance(error, OSError):
            raise as_user_error(error) from None
        raise


@contextlib.contextmanager
def _training(run_dir: Path) -> Iterator[None]:
    """Turn a failure or an interrupt while training into a true one-line report; remove temporaries."""
    try:
        yield
    except KeyboardInterrupt as interrupt:  # SIGINT, or SIGTERM (gps.errors.Terminated)
        remove_temporaries(run_dir)
        raise RunInterrupted(run_dir, completed_iterations(run_dir), interrupt_signal(interrupt)) from None
    except (OSError, RunError) as error:
        remove_temporaries(run_dir)
        completed = completed_iterations(run_dir)
        kept = f"{completed} completed iteration(s) are kept" if completed else "no iteration completed"
        if isinstance(error, OSError):  # a full disk, say: once fixed, the run goes on where it stopped
            raise RunError(f"{describe_os_error(error)}; {kept}; 'gps resume {run_dir}' continues") from error
        raise RunError(f"{error}; {kept}") from error


def start_run(config: ExperimentConfig, run_dir: Path, overrides: list[str], exp_dir: Path,
              display: ProgressDisplay) -> Path:
    """Create ``run_dir`` and train ``config.iterations`` iterations from scratch.

    Raises:
        UserError: the folder is taken or cannot be created, or the config cannot run; nothing is written.
        RunError: training failed (a simulator blow-up, a full disk); the folder can be resumed.
        RunInterrupted: SIGINT or SIGTERM after the folder was written; it can be resumed.
    """
    run_dir = Path(run_dir)
    _check_new_run_dir(run_dir)
    run = _build(run_dir, config, display)  # before creating anything, so bad config writes nothing
    state = run.algorithm.initial_state()
    with contextlib.ExitStack() as held:  # the folder's lock, until training ends
        with _creating(run_dir, held):
            atomic_write_json(run_dir / CONFIG_FILE, {**config.to_json(), "overrides": overrides,
                                                      "experiment": str(Path(exp_dir))})
        display.message(f"run folder: {run_dir}")
        display.message(f"task {config.task_name}, algorithm {config.algorithm_name}, seed {config.seed}, "
                        f"{config.iterations} iterations, {run.task.agent.n_conditions} conditions × "
                        f"{run.task.samples_per_condition} samples")
        with _training(run_dir):
            run.train(state, 0, config.iterations, 0, 0)
    return run_dir


def read_run(run_dir: Path) -> tuple[ExperimentConfig, dict | None]:
    """A run folder's saved config and its last ``metrics.jsonl`` record (None if no iteration completed)."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise UserError(f"run folder {run_dir} does not exist")
    saved = load_json(run_dir / CONFIG_FILE, "run config")
    if not isinstance(saved, dict):
        raise UserError(f"run config {run_dir / CONFIG_FILE} is malformed")
    config = config_from_json(saved, str(run_dir / CONFIG_FILE))
    records = read_jsonl(run_dir / METRICS_FILE)
    if not records:
        return config, None
    last = records[-1]
    if not isinstance(last, dict) or not all(isinstance(last.get(key), int) and not isinstance(last[key], bool)
                                             for key in ("iteration", "episodes_total", "env_steps_total")):
        raise UserError(f"{run_dir / METRICS_FILE}: the last line lacks its iteration number or totals")
    if last["iteration"] != len(records) - 1:
        raise UserError(f"{run_dir / METRICS_FILE}: {len(records)} line(s), but the last is iteration "
                        f"{last['iteration']} (expected iterations 0 to {len(records) - 1} in order)")
    return config, last


def _check_run_writable(run_dir: Path) -> None:
    """Refuse, before any work, a run folder (or its checkpoints or metrics) that cannot be written."""
    check_writable(run_dir, "run folder")
    for folder in (run_dir / CHECKPOINT_DIR, run_dir / "plots"):
        if folder.is_dir():
            check_writable(folder, "run folder")
    metrics = run_dir / METRICS_FILE
    if metrics.exists():
        try:
            os.close(os.open(metrics, os.O_WRONLY | os.O_APPEND))
        except OSError as error:
            raise UserError(f"run folder {run_dir} is not writable ({describe_os_error(error)})") from None


def resume_run(run_dir: Path, iterations: int | None, display: ProgressDisplay) -> Path:
    """Continue a run from its last completed iteration (from iteration 0 if none completed).

    Temporaries a killed run left are removed first; nothing else is changed before training. The
    folder's lock is held throughout: a run or resume still writing it makes this a ``UserError``.
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise UserError(f"run folder {run_dir} does not exist")
    with run_folder_lock(run_dir):
        return _resume_locked(run_dir, iterations, display)


def _resume_locked(run_dir: Path, iterations: int | None, display: ProgressDisplay) -> Path:
    config, last = read_run(run_dir)
    stop = iterations if iterations is not None else config.iterations
    run = _build(run_dir, config, display)
    if last is None:
        state, start, episodes_total, steps_total = run.algorithm.initial_state(), 0, 0, 0
    else:
        state = run.load_checkpoint(last["iteration"])
        start, episodes_total, steps_total = last["iteration"] + 1, last["episodes_total"], last["env_steps_total"]
    if start >= stop:
        display.message(f"run {run_dir} already has {start} iterations (asked for {stop}); nothing to do"
                        if iterations is not None else
                        f"run {run_dir} already has {start} iterations, its target of {stop}; "
                        f"'gps resume {run_dir} --iterations N' trains it further")
        return run_dir
    _check_run_writable(run_dir)
    remove_temporaries(run_dir)
    if stop != config.iterations:  # the new target, so that a plain resume after an interrupt goes on to it
        saved = load_json(run_dir / CONFIG_FILE, "run config")
        atomic_write_json(run_dir / CONFIG_FILE, {**saved, "iterations": stop})
    display.message(f"resuming {run_dir} at iteration {start} of {stop}" if start
                    else f"restarting {run_dir} at iteration 0 of {stop} (no iteration had completed)")
    with _training(run_dir):
        run.train(state, start, stop, episodes_total, steps_total)
    return run_dir
