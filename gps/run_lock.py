"""One writer per run folder: an exclusive lock on the folder, held while a process writes it.

Two ``gps run --out SAME`` started together, or a ``gps resume`` while the run still trains, would
otherwise both append to ``metrics.jsonl`` and leave a folder that no resume accepts. The lock is
``flock`` on the folder itself: nothing is written to take it, the kernel drops it when its process
ends however it ends (a SIGKILL included), so a killed run never blocks its resume, and processes
started with ``spawn`` (the background sampler) do not inherit it.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
from pathlib import Path
from typing import Iterator

from gps.errors import UserError, describe_os_error


@contextlib.contextmanager
def run_folder_lock(run_dir: Path) -> Iterator[None]:
    """Hold the exclusive lock of the existing folder ``run_dir`` while the block runs.

    Raises:
        UserError: another process holds it, or the folder cannot be opened.
    """
    try:
        descriptor = os.open(run_dir, os.O_RDONLY | os.O_DIRECTORY)
    except OSError as error:
        raise UserError(f"cannot open run folder {describe_os_error(error)}") from None
    try:
        try:
            fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise UserError(f"run folder {run_dir} is in use by another gps process (a run or resume still "
                            "writing it); wait for it to end, or use another folder") from None
        yield
    finally:
        os.close(descriptor)  # releases the lock
