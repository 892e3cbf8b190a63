"""The Ray backend when things go wrong: a killed or terminated driver leaves no Ray process behind,
SIGTERM is the command line's clean exit, and a cluster address nobody serves is one line.

Each test drives ``gps run`` as a user would, in a process of its own, on a loopback cluster.
Skipped where the ``ray`` extra is not installed; the process checks read ``/proc`` (Linux).
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("ray", reason="the Ray backend needs the 'ray' extra: pip install -e '.[ray]'")
if not Path("/proc/self/environ").exists():
    pytest.skip("finding a cluster's processes reads /proc", allow_module_level=True)

from gps.sampling.ray_reaper import marked_processes  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
READY_WITHIN_S = 120  # Ray's start-up and the workers' simulators, on a loaded 2-core machine
GONE_WITHIN_S = 5


def gps_run(out: Path, *overrides: str) -> subprocess.Popen:
    environment = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "RAY_USAGE_STATS_ENABLED": "0",
                   "PYTHONPATH": os.pathsep.join(p for p in (str(REPO), os.environ.get("PYTHONPATH")) if p)}
    environment.pop("RAY_ADDRESS", None)
    command = [sys.executable, "-m", "gps.cli", "run", "arm_reach", "--seed", "0", "--iterations", "3",
               "--out", str(out), "--set", "sampling.backend=ray", "--set", "sampling.workers=2", *overrides]
    return subprocess.Popen(command, cwd=REPO, env=environment, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def ray_workers() -> list[int]:
    """The marked processes that are Ray workers (``ray::...`` in their command line)."""
    workers = []
    for pid in marked_processes():
        try:
            if Path(f"/proc/{pid}/cmdline").read_bytes().startswith(b"ray::"):
                workers.append(pid)
        except OSError:
            continue
    return workers


def wait_for_workers(process: subprocess.Popen) -> None:
    deadline = time.monotonic() + READY_WITHIN_S
    while not ray_workers():
        if process.poll() is not None:
            pytest.fail(f"gps run ended before its Ray workers started: {process.communicate()[1]}")
        if time.monotonic() > deadline:
            process.kill()
            pytest.fail(f"no Ray worker started within {READY_WITHIN_S} s")
        time.sleep(0.2)


def alive_after(seconds: float) -> list[int]:
    """The cluster processes still alive ``seconds`` from now (polling, so it returns once none is)."""
    deadline = time.monotonic() + seconds
    while marked_processes() and time.monotonic() < deadline:
        time.sleep(0.1)
    return [pid for pid in marked_processes() if not _is_zombie(pid)]


def _is_zombie(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
    except (OSError, IndexError):
        return True


@pytest.fixture(autouse=True)
def no_cluster_before():
    assert not marked_processes(), "a Ray cluster of an earlier run is still alive"
    yield


@pytest.mark.parametrize("kill", [signal.SIGKILL, signal.SIGTERM], ids=["SIGKILL", "SIGTERM"])
def test_no_ray_process_outlives_its_driver(tmp_path, kill):
    process = gps_run(tmp_path / "run")
    wait_for_workers(process)
    process.send_signal(kill)
    _, err = process.communicate(timeout=60)
    assert alive_after(GONE_WITHIN_S) == []
    if kill == signal.SIGTERM:  # the command line's clean exit, not Ray's handler's
        assert process.returncode == 143, err
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("gps: interrupted (SIGTERM); "), err
    else:
        assert process.returncode == -signal.SIGKILL


def test_a_finished_run_leaves_no_ray_process(tmp_path):
    process = gps_run(tmp_path / "run", "--iterations", "1")
    _, err = process.communicate(timeout=600)
    assert process.returncode == 0, err
    assert alive_after(GONE_WITHIN_S) == []


def test_an_address_nobody_serves_is_one_line_and_writes_nothing(tmp_path):
    with socket.socket() as probe:  # a loopback port that was free a moment ago
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    started = time.monotonic()
    process = gps_run(tmp_path / "run", "--set", f"sampling.address=127.0.0.1:{port}")
    _, err = process.communicate(timeout=120)
    assert time.monotonic() - started < 30
    assert process.returncode == 2, err
    assert err.strip().splitlines() == [f"gps: error: sampling.address '127.0.0.1:{port}': no Ray cluster there "
                                        "(Connection refused); start one with 'ray start --head' or leave "
                                        "sampling.address unset for a local one"], err
    assert not (tmp_path / "run").exists()
