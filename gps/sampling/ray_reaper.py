"""A watcher that stops the local Ray cluster a driver started when the driver ends, however it ends.

``ray.shutdown()`` stops the cluster when the driver closes its sampler, but a driver killed with
SIGKILL never gets there, and some of Ray's helper processes (its dashboard and runtime-env
agents) outlive even a clean shutdown by many seconds. So before starting the cluster the driver
starts this watcher in a session of its own, holding the write end of a pipe to its standard input,
and marks the environment it starts the cluster with (``GPS_RAY_CLUSTER=<marker>``): every Ray
process inherits the mark. When the pipe closes — the driver closed it after ``ray.shutdown()``, or
the kernel did when the driver died — the watcher kills every process carrying the mark.

It reads ``/proc``, so it stops what it finds on Linux; elsewhere it finds nothing and exits. It
runs as a script with the standard library only, so that it starts fast and needs no import path.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

MARK_VARIABLE = "GPS_RAY_CLUSTER"
KILL_WITHIN_S = 10.0  # how long the watcher keeps killing marked processes before it gives up


def marked_processes(marker: str | None = None) -> list[int]:
    """The processes whose environment holds ``GPS_RAY_CLUSTER=<marker>`` (any marker if None),
    this one excepted; [] where there is no ``/proc``."""
    prefix = f"{MARK_VARIABLE}={marker}" if marker is not None else f"{MARK_VARIABLE}="
    found = []
    try:
        entries = os.listdir("/proc")
    except OSError:
        return []
    for entry in entries:
        if not entry.isdigit() or int(entry) == os.getpid():
            continue
        try:
            environment = Path(f"/proc/{entry}/environ").read_bytes().split(b"\0")
        except OSError:  # gone, or not ours to read
            continue
        if any(item.decode(errors="replace") == prefix if marker is not None else
               item.startswith(prefix.encode()) for item in environment):
            found.append(int(entry))
    return found


def kill_marked(marker: str) -> list[int]:
    """SIGKILL every process marked ``marker`` until none is left (or ``KILL_WITHIN_S`` passed);
    returns those still alive."""
    deadline = time.monotonic() + KILL_WITHIN_S
    while True:
        alive = marked_processes(marker)
        if not alive or time.monotonic() > deadline:
            return alive
        for pid in alive:
            try:
                os.kill(pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
        time.sleep(0.05)


def start_watcher(marker: str) -> subprocess.Popen:
    """Start the watcher for ``marker``; closing its ``stdin`` (or this process ending) sets it off."""
    environment = {key: value for key, value in os.environ.items() if key != MARK_VARIABLE}
    return subprocess.Popen([sys.executable, "-S", str(Path(__file__).resolve()), marker], stdin=subprocess.PIPE,
                            stdout=subprocess.DEVNULL, env=environment, start_new_session=True)


def stop_watcher(watcher: subprocess.Popen, timeout: float = KILL_WITHIN_S + 5) -> None:
    """Set the watcher off now and wait for it to finish killing."""
    if watcher.stdin is not None:
        watcher.stdin.close()
    try:
        watcher.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        watcher.kill()
        watcher.wait()


def _watch(marker: str) -> None:
    for number in (signal.SIGINT, signal.SIGHUP):  # the driver's terminal is not the watcher's
        signal.signal(number, signal.SIG_IGN)
    while sys.stdin.buffer.read(4096):  # returns b"" once every write end is closed
        pass
    kill_marked(marker)


if __name__ == "__main__":
    _watch(sys.argv[1])
