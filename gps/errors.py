"""The errors the command line reports as one line: bad input (exit 2), a failed run (exit 1), an interrupt."""

from __future__ import annotations

import contextlib
import signal
from pathlib import Path
from typing import Iterator


class UserError(Exception):
    """Bad input from the user: a path, a hyperparameter, an override, a checkpoint.

    The message is a complete one-line explanation naming the problem.
    """


class ConfigError(UserError, ValueError):
    """An invalid configuration: a wrong type, a value out of range, an unknown or malformed key.

    Raised by :mod:`gps.config` (types, keys, overrides) and :mod:`gps.checks` (ranges) for every
    configuration, however it was built; a ``ValueError`` too, for code that builds configs itself.
    """


class RunError(Exception):
    """A run could not go on: a simulator blow-up, NaN dynamics, no PD solution, a full disk.

    Completed iterations stay on disk; the message names what failed and where.
    """


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread so that it unwinds and cleans up exactly like Ctrl-C."""


class RunInterrupted(Exception):
    """A run stopped by SIGINT or SIGTERM after its folder was written.

    Args:
        run_dir: the run folder.
        completed: iterations on record in its ``metrics.jsonl``.
        signal_number: ``signal.SIGINT`` or ``signal.SIGTERM``.
    """

    def __init__(self, run_dir: Path, completed: int, signal_number: int) -> None:
        self.run_dir, self.completed, self.signal_number = Path(run_dir), completed, signal_number
        super().__init__(self.describe())

    def describe(self) -> str:
        """What was saved, and how to go on: a message that is true whenever the run was stopped."""
        name = signal.Signals(self.signal_number).name
        if self.completed == 0:
            return f"interrupted ({name}); no iteration completed; 'gps resume {self.run_dir}' starts it again"
        plural = "iteration is" if self.completed == 1 else "iterations are"
        return (f"interrupted ({name}); {self.completed} completed {plural} saved in {self.run_dir}; "
                f"continue with 'gps resume {self.run_dir}'")


def interrupt_signal(interrupt: KeyboardInterrupt) -> int:
    """The signal behind a ``KeyboardInterrupt``: SIGTERM for :class:`Terminated`, else SIGINT."""
    return signal.SIGTERM if isinstance(interrupt, Terminated) else signal.SIGINT


@contextlib.contextmanager
def deferred_interrupts() -> Iterator[None]:
    """Hold SIGINT and SIGTERM while the block runs; one that came is raised again when it ends.

    For importing extension modules (torch, MuJoCo, pinocchio) and for matplotlib's renderer:
    an interrupt inside C++ code that calls back into Python can surface as another error
    (``ImportError: initialization failed``, ``ValueError: Invalid bounding box``) or be
    swallowed. A Python-level handler that only records the signal holds it whatever thread
    the kernel delivers it to (a signal mask would hold it only for this thread's share).
    """
    received: list[int] = []
    try:
        with interrupt_handlers(lambda number, frame: received.append(number)):
            yield
    finally:
        if received:
            signal.raise_signal(received[0])  # now handled as it would have been


@contextlib.contextmanager
def interrupt_handlers(handler, afterwards=None) -> Iterator[None]:
    """Install ``handler`` for SIGINT and SIGTERM while the block runs.

    Afterwards each signal gets ``afterwards`` if given, else the handler it had before (the
    default one where that was not set from Python). Outside the main thread signals are not
    ours to change: the block runs with them untouched.
    """
    try:
        previous = {number: signal.signal(number, handler) for number in (signal.SIGINT, signal.SIGTERM)}
    except ValueError:
        yield
        return
    try:
        yield
    finally:
        for number, before in previous.items():
            signal.signal(number, afterwards if afterwards is not None else before if before is not None
                          else signal.SIG_DFL)


def describe_os_error(error: OSError) -> str:
    """One line naming the path and the reason, e.g. ``/x/run: Permission denied``."""
    reason = error.strerror or str(error)
    if error.filename is None:
        return reason
    if error.filename2 is not None:
        return f"{error.filename} -> {error.filename2}: {reason}"
    return f"{error.filename}: {reason}"
