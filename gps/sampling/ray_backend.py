"""Rollouts on Ray workers (``sampling.backend = "ray"``): the same samples as in this process.

Each worker is a Ray actor holding its own copy of the simulator, built from the task's config
(``task_config.build()``, as the driver built its own). The driver draws all the noise, splits an
iteration's rollouts into ``workers`` contiguous chunks (in the order conditions, then samples),
sends each worker its chunk's policies (local controllers, or the global policy with its weights)
and noise, and concatenates the returned samples. A rollout depends only on its policy, condition
and noise, and each worker rolls out as the local backend does (batched, one BLAS and torch
thread), so the samples are bit-identical whatever the backend and the number of workers. A
failure is the one the local backend would raise first: the first failing chunk's.

The cluster: ``sampling.address`` if set, else ``RAY_ADDRESS`` (``ray.init(address=...)``, for a
cluster that runs already; its nodes need this project installed), else a local cluster with as
many CPUs as the machine has (at least ``workers × threads``) on the loopback interface
(127.0.0.1), without dashboard or usage statistics, which puts this checkout on the workers'
``PYTHONPATH``. Ray resolves a loopback node address to
the machine's outward one, looking its route up; for the local cluster that lookup is switched off
(``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0``, Ray's single-machine mode), so the node is 127.0.0.1.
A :class:`RaySampler` holds its workers from its first request to :meth:`RaySampler.close`, which
kills them and stops the local cluster it started; a watcher process (:mod:`gps.sampling.ray_reaper`)
stops that cluster's every process when the driver ends, however it ends. ``ray.init`` would
install SIGTERM handlers of its own; the process keeps its own (the command line's clean exit)
while Ray starts and after (:func:`_own_signal_handlers`). A configured address is tried before Ray is
(:func:`check_ray_address`), so that a cluster nobody runs there is one line, not Ray's retries.
"""

from __future__ import annotations

import contextlib
import logging
import os
import secrets
import signal
import socket
import subprocess
import sys
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np

from gps.errors import RunError, UserError, deferred_interrupts
from gps.samples import SampleBatch
from gps.sampling.base import Request, Sampler
from gps.sampling.config import SamplingConfig
from gps.sampling.ray_reaper import MARK_VARIABLE, start_watcher, stop_watcher

_PROJECT_ROOT = str(Path(__file__).resolve().parents[2])
NO_FAILURE_HANDLER = "RAY_DISABLE_FAILURE_SIGNAL_HANDLER"
ADDRESS_TIMEOUT_S = 5.0  # how long a configured cluster address may take to accept a connection


def require_ray():
    """The ``ray`` module; a UserError naming the extra to install when it is missing. Imported here
    first, Ray installs no C++ failure signal handler (see :func:`_own_signal_handlers`)."""
    os.environ.setdefault(NO_FAILURE_HANDLER, "1")
    try:
        import ray
    except ModuleNotFoundError:
        raise UserError("sampling.backend = 'ray' needs Ray: pip install -e '.[ray]'") from None
    return ray


def check_ray_address(address: str | None) -> None:
    """Refuse a cluster address (``sampling.address``, else ``RAY_ADDRESS``) where nothing accepts a
    connection within ``ADDRESS_TIMEOUT_S``; ``auto``, ``local`` and no address pass."""
    address = address or os.environ.get("RAY_ADDRESS") or None
    if address is None or address in ("auto", "local"):
        return
    host, _, port = address.removeprefix("ray://").rpartition(":")
    if not host or not port.isdecimal():
        raise UserError(f"sampling.address {address!r} is not HOST:PORT (or ray://HOST:PORT)")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=ADDRESS_TIMEOUT_S).close()
    except OSError as error:
        reason = "no answer" if isinstance(error, TimeoutError) else (error.strerror or str(error))
        raise UserError(f"sampling.address {address!r}: no Ray cluster there ({reason}); start one with "
                        "'ray start --head' or leave sampling.address unset for a local one") from None


def _connect(address: str | None, cpus: int) -> subprocess.Popen | None:
    """Join the configured cluster, or start a loopback one with at least ``cpus`` CPUs; nothing
    else is reached. Returns the watcher of the local cluster this started (``close`` stops both),
    None if it joined a cluster or Ray was initialised already in this process."""
    ray = require_ray()
    if ray.is_initialized():
        return None
    address = address or os.environ.get("RAY_ADDRESS") or None
    with _own_signal_handlers():
        if address is None:
            return _start_local_cluster(cpus)
        check_ray_address(address)
        try:
            with deferred_interrupts():  # see _start_local_cluster
                ray.init(address=address, include_dashboard=False, log_to_driver=False,
                         logging_level=logging.WARNING,
                         runtime_env={"env_vars": {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}})
        except BaseException:
            if ray.is_initialized():
                ray.shutdown()
            raise
        return None


@contextlib.contextmanager
def _own_signal_handlers() -> Iterator[None]:
    """Keep this process's SIGINT and SIGTERM handling while Ray starts and after.

    ``ray.init`` installs a Python SIGTERM handler that exits with status 15 and says nothing
    (through ``ray._private.utils``, set aside meanwhile), and its core worker a C++ one (abseil's
    failure signal handler) that prints a stack and aborts the process after Python's handler
    ran, which :func:`require_ray` keeps out (``RAY_DISABLE_FAILURE_SIGNAL_HANDLER=1``, read when
    Ray is imported; the cluster's processes inherit it). The Python handlers are put back after it
    in any case.
    """
    handlers = {number: signal.getsignal(number) for number in (signal.SIGINT, signal.SIGTERM)}
    utils = sys.modules.get("ray._private.utils")
    installer = getattr(utils, "set_sigterm_handler", None)
    if installer is not None:
        utils.set_sigterm_handler = lambda handler: None
    try:
        yield
    finally:
        if installer is not None:
            utils.set_sigterm_handler = installer
        for number, handler in handlers.items():
            if handler is not None:
                signal.signal(number, handler)


def _start_local_cluster(cpus: int) -> subprocess.Popen:
    """``ray.init`` a loopback cluster whose processes carry a fresh mark, under a watcher for it."""
    ray = require_ray()
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"  # read when Ray is imported: the node is 127.0.0.1
    if "ray._private.ray_constants" in sys.modules:  # imported before this: the same switch, set directly
        sys.modules["ray._private.ray_constants"].ENABLE_RAY_CLUSTER = False
    python_path = os.pathsep.join(p for p in (_PROJECT_ROOT, os.environ.get("PYTHONPATH")) if p)
    marker = f"{os.getpid()}-{secrets.token_hex(4)}"
    watcher = start_watcher(marker)
    os.environ[MARK_VARIABLE] = marker  # inherited by the processes ray.init starts, and theirs
    try:
        # An interrupt inside ray.init leaves Ray half started, and the process crashes as it exits
        # (SIGSEGV): it is held until Ray is up, then raised, and Ray is shut down cleanly.
        with deferred_interrupts():
            ray.init(address="local", num_cpus=max(cpus, os.cpu_count() or 1), include_dashboard=False,
                     log_to_driver=False, logging_level=logging.WARNING, _node_ip_address="127.0.0.1",
                     runtime_env={"env_vars": {"PYTHONPATH": python_path, "RAY_USAGE_STATS_ENABLED": "0",
                                               "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0",
                                               "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}})
    except BaseException:
        if ray.is_initialized():
            ray.shutdown()
        stop_watcher(watcher)
        raise
    finally:
        os.environ.pop(MARK_VARIABLE, None)
    return watcher


@contextlib.contextmanager
def _handler_errors_kept() -> Iterator[None]:
    """Inside Ray's calls, what a signal handler raises (the command line's ``Terminated`` for SIGTERM)
    comes out as a plain ``KeyboardInterrupt``, which would report SIGINT; re-raise the handler's own."""
    raised: list[BaseException] = []
    previous = {number: signal.getsignal(number) for number in (signal.SIGINT, signal.SIGTERM)}

    def recording(number, frame) -> None:
        try:
            previous[number](number, frame)
        except BaseException as error:
            raised.append(error)
            raise

    try:
        for number, handler in previous.items():
            if callable(handler):  # a Python handler, which may raise; the others raise nothing
                signal.signal(number, recording)
    except ValueError:  # not the main thread: signals are not this thread's to handle
        yield
        return
    try:
        yield
    except KeyboardInterrupt as error:
        if raised and raised[0] is not error:
            raise raised[0] from None
        raise
    finally:
        for number, handler in previous.items():
            if callable(handler):
                signal.signal(number, handler)


class _Worker:
    """A Ray actor's state: one agent, built from the task config."""

    def __init__(self, task_config: Any, config: SamplingConfig) -> None:
        from gps.sampling.local import LocalSampler

        self.sampler = LocalSampler(task_config.build().agent, config)

    def sample(self, policies, conditions, noises) -> list[SampleBatch]:
        from gps.threads import single_threaded

        with single_threaded():  # as the runner samples locally
            return self.sampler.sample(policies, conditions, noises)


def chunks(counts: Sequence[int], workers: int) -> list[list[tuple[int, int, int]]]:
    """Split rollouts (``counts[i]`` of entry i, in order) into ``workers`` contiguous chunks.

    Returns:
        per chunk, its parts ``(entry, first sample, stop)``; chunks differ in size by one at most,
        and a chunk may be empty when there are fewer rollouts than workers.
    """
    total = int(sum(counts))
    bounds = [total * w // workers for w in range(workers + 1)]
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(int)
    result = []
    for lo, hi in zip(bounds[:-1], bounds[1:]):
        parts = []
        for entry, count in enumerate(counts):
            start, stop = max(lo, offsets[entry]), min(hi, offsets[entry] + count)
            if start < stop:
                parts.append((entry, int(start - offsets[entry]), int(stop - offsets[entry])))
        result.append(parts)
    return result


def concatenate(batches: Sequence[SampleBatch]) -> SampleBatch:
    """One batch of the rollouts of several batches of one condition, in order."""
    if len(batches) == 1:
        return batches[0]
    arrays = {}
    for name in ("X", "U", "noise", "ee_jacobians", "obs", "images"):
        values = [getattr(batch, name) for batch in batches]
        arrays[name] = None if values[0] is None else np.concatenate(values)
    return SampleBatch(layout=batches[0].layout, **arrays)


class RaySampler(Sampler):
    """Each request split over ``config.workers`` Ray actors, begun at ``submit``; see the module docstring.

    Args:
        task_config: the config that built the driver's task; each actor builds it again.
        config: ``workers``, ``address``, ``batch`` and ``threads`` (batch stepping threads per actor).
    """

    runs_elsewhere = True

    def __init__(self, task_config: Any, config: SamplingConfig) -> None:
        super().__init__()
        self.task_config = task_config
        self.config = config
        self._actors: list = []
        self._watcher: subprocess.Popen | None = None  # of the local cluster this started
        self._work: list = []
        self._futures: list = []
        self._entries = 0

    def _pool(self) -> list:
        if not self._actors:
            ray = require_ray()
            self._watcher = _connect(self.config.address, self.config.workers * self.config.threads)
            actor = ray.remote(num_cpus=self.config.threads)(_Worker)
            self._actors = [actor.remote(self.task_config, self.config) for _ in range(self.config.workers)]
        return self._actors

    def _start(self, request: Request) -> None:
        policies, conditions, noises = request
        if not noises or any(noise.ndim != 3 or noise.shape[0] == 0 for noise in noises):
            raise ValueError(f"the Ray backend needs at least one rollout (N, T, dU) per entry, got "
                             f"{[noise.shape for noise in noises]}")
        self._work = chunks([noise.shape[0] for noise in noises], self.config.workers)
        self._entries = len(noises)
        with _handler_errors_kept():
            self._submit(policies, conditions, noises)

    def _submit(self, policies, conditions, noises) -> None:
        self._futures = [None if not parts else actor.sample.remote(
            [policies[e] for e, _, _ in parts], [conditions[e] for e, _, _ in parts],
            [noises[e][a:b] for e, a, b in parts]) for actor, parts in zip(self._pool(), self._work)]

    def _finish(self) -> tuple[list[SampleBatch], dict[str, float]]:
        """The samples; a failure is the first failing chunk's (``RunError`` if a worker died)."""
        ray = require_ray()
        work, futures, self._work, self._futures = self._work, self._futures, [], []
        pieces: list[list[SampleBatch]] = [[] for _ in range(self._entries)]
        for parts, future in zip(work, futures):
            if future is None:
                continue
            try:
                with _handler_errors_kept():
                    results = ray.get(future)
            except ray.exceptions.RayTaskError as error:
                cause = getattr(error, "cause", None)
                raise (cause if isinstance(cause, Exception) else error) from None
            except ray.exceptions.RayActorError as error:
                raise RunError(f"a Ray sampling worker died: {error}") from None
            for (entry, _, _), result in zip(parts, results):
                pieces[entry].append(result)
        return [concatenate(entry) for entry in pieces], {}

    def close(self) -> None:
        """Kill the actors and stop the local cluster this sampler started; safe to call twice."""
        super().close()
        actors, self._actors, self._work, self._futures = self._actors, [], [], []
        watcher, self._watcher = self._watcher, None
        if not actors and watcher is None:
            return
        ray = require_ray()
        for actor in actors:
            ray.kill(actor)
        if watcher is not None:
            if ray.is_initialized():
                ray.shutdown()
            stop_watcher(watcher)  # and whatever of the cluster outlived the shutdown
