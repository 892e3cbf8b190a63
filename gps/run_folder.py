"""A run folder: its config, its metrics, its checkpoints, its lock, and the errors that concern it.

A run folder is always recoverable: everything a run writes is atomic, a failure or an interrupt
(SIGINT, SIGTERM) removes the temporaries it leaves, and ``gps resume`` continues from the last
completed iteration — or starts iteration 0 again if none completed. One process writes a folder
at a time (:func:`gps.run_lock.run_folder_lock`).

Layout::

    config.json                       the experiment's config, overrides and folder
    metrics.jsonl                     one record per completed iteration, in order
    checkpoints/iteration_NNNN/       the algorithm's state after iteration NNNN (the latest two)
    plots/, progress.csv, tensorboard/
"""

from __future__ import annotations

import contextlib
import datetime
import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

from gps.algorithms.base import Algorithm
from gps.errors import RunError, RunInterrupted, UserError, describe_os_error, interrupt_signal
from gps.experiment import ExperimentConfig, config_from_json
from gps.io import append_jsonl, atomic_write_json, check_writable, is_temporary, load_json, read_jsonl
from gps.io import remove_temporaries
from gps.run_lock import run_folder_lock

CONFIG_FILE = "config.json"
METRICS_FILE = "metrics.jsonl"
CHECKPOINT_DIR = "checkpoints"
PLOTS_DIR = "plots"
ITERATION_FILE = "iteration.json"
KEEP_CHECKPOINTS = 2  # the latest ones; resuming needs only the last (~4 MB per arm condition each)


def checkpoint_path(run_dir: Path, iteration: int) -> Path:
    return Path(run_dir) / CHECKPOINT_DIR / f"iteration_{iteration:04d}"


def completed_iterations(run_dir: Path) -> int:
    """The number of iterations on record in ``RUN_DIR/metrics.jsonl`` (0 if it is missing or unreadable)."""
    try:
        return len(read_jsonl(Path(run_dir) / METRICS_FILE))
    except (UserError, OSError, UnicodeDecodeError):
        return 0


def default_run_dir(exp_dir: Path, seed: int) -> Path:
    """``EXP/runs/<date>-<time>-seed<seed>``, with a suffix if that exists already."""
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    base = Path(exp_dir) / "runs" / f"{stamp}-seed{seed}"
    candidate, suffix = base, 1
    while candidate.exists():
        candidate = base.with_name(f"{base.name}-{suffix}")
        suffix += 1
    return candidate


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


@dataclass(frozen=True)
class RunFolder:
    """The files of one run under ``path``, and the rules for writing them."""

    path: Path

    @property
    def metrics_file(self) -> Path:
        return self.path / METRICS_FILE

    @property
    def plots_dir(self) -> Path:
        return self.path / PLOTS_DIR

    def records(self) -> list[dict]:
        return read_jsonl(self.metrics_file)

    def append_metrics(self, record: dict) -> None:
        append_jsonl(self.metrics_file, record)

    # -- checkpoints ------------------------------------------------------------------------------

    def save_checkpoint(self, algorithm: Algorithm, state: Any, iteration: int) -> None:
        """Write ``checkpoints/iteration_NNNN/`` atomically (build in a temporary folder, rename)."""
        final = checkpoint_path(self.path, iteration)
        tmp = final.with_name(final.name + ".tmp")
        if tmp.exists():
            shutil.rmtree(tmp)
        try:
            tmp.mkdir(parents=True)
            algorithm.save_checkpoint(state, tmp)
            atomic_write_json(tmp / ITERATION_FILE, {"iteration": iteration})
            if final.exists():  # left by a crash after the checkpoint but before its metrics line
                shutil.rmtree(final)
            os.replace(tmp, final)
        except BaseException:  # a full disk or an interrupt: no partial checkpoint folder stays
            shutil.rmtree(tmp, ignore_errors=True)
            raise

    def prune_checkpoints(self, iteration: int) -> None:
        """Delete checkpoints older than the latest ``KEEP_CHECKPOINTS`` completed iterations."""
        for old in (self.path / CHECKPOINT_DIR).glob("iteration_*"):
            suffix = old.name.removeprefix("iteration_")
            if suffix.isdigit() and int(suffix) <= iteration - KEEP_CHECKPOINTS:
                shutil.rmtree(old, ignore_errors=True)

    def load_checkpoint(self, algorithm: Algorithm, iteration: int) -> Any:
        path = checkpoint_path(self.path, iteration)
        if not path.is_dir():
            raise UserError(f"checkpoint for iteration {iteration} is missing ({path})")
        marker = load_json(path / ITERATION_FILE, "checkpoint marker")
        if not isinstance(marker, dict) or marker.get("iteration") != iteration:
            raise UserError(f"checkpoint {path} does not hold iteration {iteration}")
        return algorithm.load_checkpoint(path)

    # -- creating, resuming -----------------------------------------------------------------------

    def check_new(self) -> None:
        """The folder is free for a new run: absent, or empty but for temporaries a killed run left."""
        run_dir = self.path
        if run_dir.exists() and not run_dir.is_dir():
            raise UserError(f"run folder {run_dir} exists and is not a folder; choose another --out")
        if run_dir.is_dir():
            try:
                contents = [child for child in run_dir.iterdir() if not is_temporary(child.name)]
            except OSError as error:
                raise UserError(f"cannot read run folder {describe_os_error(error)}") from None
            if contents:
                raise UserError(f"run folder {run_dir} already exists and is not empty; use 'gps resume "
                                f"{run_dir}' to continue it or choose another --out")

    def create(self, config: ExperimentConfig, overrides: list[str], exp_dir: Path,
               held: contextlib.ExitStack) -> None:
        """Create the folder, take its lock into ``held`` (held until ``held`` closes) and write its
        config; if that fails or is interrupted, remove everything it created.

        Another process holding the folder, or having filled it since :meth:`check_new`, is a
        ``UserError`` that removes nothing. An OS error (a read-only folder, a path under a file or
        under ``/proc``, a full disk) becomes a ``UserError`` naming the path.
        """
        run_dir = self.path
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
        self.check_new()
        try:
            remove_temporaries(run_dir)
            atomic_write_json(run_dir / CONFIG_FILE, {**config.to_json(), "overrides": overrides,
                                                      "experiment": str(Path(exp_dir))})
        except BaseException as error:
            remove_what_was_created()
            if isinstance(error, OSError):
                raise as_user_error(error) from None
            raise

    def lock(self) -> contextlib.AbstractContextManager[None]:
        """The folder's exclusive lock (a ``UserError`` if another process holds it)."""
        return run_folder_lock(self.path)

    def check_writable(self) -> None:
        """Refuse, before any work, a folder (or its checkpoints or metrics) that cannot be written."""
        check_writable(self.path, "run folder")
        for folder in (self.path / CHECKPOINT_DIR, self.plots_dir):
            if folder.is_dir():
                check_writable(folder, "run folder")
        if self.metrics_file.exists():
            try:
                os.close(os.open(self.metrics_file, os.O_WRONLY | os.O_APPEND))
            except OSError as error:
                raise UserError(f"run folder {self.path} is not writable ({describe_os_error(error)})") from None

    def set_target(self, iterations: int) -> None:
        """Save a new iteration target, so that a plain resume after an interrupt goes on to it."""
        saved = load_json(self.path / CONFIG_FILE, "run config")
        atomic_write_json(self.path / CONFIG_FILE, {**saved, "iterations": iterations})

    def remove_temporaries(self) -> None:
        remove_temporaries(self.path)

    @contextlib.contextmanager
    def training(self) -> Iterator[None]:
        """Turn a failure or an interrupt while training into a true one-line report; remove temporaries."""
        run_dir = self.path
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
