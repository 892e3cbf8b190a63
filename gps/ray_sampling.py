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
One pool of workers is kept for the life of the process: a call for another task config, worker
count or address replaces it.
"""

from __future__ import annotations

import json
import logging
import os
import sys
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from gps.config import to_mapping
from gps.errors import RunError, UserError
from gps.policy import Policy
from gps.samples import SampleBatch

_PROJECT_ROOT = str(Path(__file__).resolve().parents[1])
# The one pool of workers, and the CPUs of the local cluster this process started (None: none).
_POOL: dict[str, Any] = {"key": None, "actors": [], "local_cpus": None}


def require_ray():
    """The ``ray`` module; a UserError naming the extra to install when it is missing."""
    try:
        import ray
    except ModuleNotFoundError:
        raise UserError("sampling.backend = 'ray' needs Ray: pip install -e '.[ray]'") from None
    return ray


def _connect(address: str | None, cpus: int) -> None:
    """Join the configured cluster, or start a loopback one; nothing else is reached."""
    ray = require_ray()
    local_cpus = _POOL["local_cpus"]
    if ray.is_initialized():
        if local_cpus is None or cpus <= local_cpus:
            return
        ray.shutdown()  # our own local cluster, too small for the new pool: start a larger one
    address = address or os.environ.get("RAY_ADDRESS") or None
    if address is not None:
        ray.init(address=address, include_dashboard=False, log_to_driver=False, logging_level=logging.WARNING,
                 runtime_env={"env_vars": {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}})
        return
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"  # read when Ray is imported: the node is 127.0.0.1
    if "ray._private.ray_constants" in sys.modules:  # imported before this: the same switch, set directly
        sys.modules["ray._private.ray_constants"].ENABLE_RAY_CLUSTER = False
    python_path = os.pathsep.join(p for p in (_PROJECT_ROOT, os.environ.get("PYTHONPATH")) if p)
    cpus = max(cpus, os.cpu_count() or 1)
    _POOL["local_cpus"] = cpus
    ray.init(address="local", num_cpus=cpus, include_dashboard=False, log_to_driver=False,
             logging_level=logging.WARNING, _node_ip_address="127.0.0.1",
             runtime_env={"env_vars": {"PYTHONPATH": python_path, "RAY_USAGE_STATS_ENABLED": "0",
                                       "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0",
                                       "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}})


class _Worker:
    """A Ray actor's state: one agent, built from the task config."""

    def __init__(self, task_config: Any) -> None:
        self.agent = task_config.build().agent

    def sample(self, policies, conditions, noises, batch: bool, threads: int) -> list[SampleBatch]:
        from gps.sampling import SamplingConfig, sample_conditions
        from gps.threads import single_threaded

        with single_threaded():  # as the runner samples locally
            return sample_conditions(self.agent, policies, conditions, noises,
                                     SamplingConfig(batch=batch, threads=threads))


def _pool(task_config: Any, workers: int, address: str | None, threads: int) -> list:
    key = (json.dumps(to_mapping(task_config), sort_keys=True), type(task_config).__qualname__, workers, address,
           threads)
    if _POOL["key"] != key:
        ray = require_ray()
        for old in _POOL["actors"]:  # their CPUs are the new pool's
            ray.kill(old)
        _POOL["actors"] = []
        _connect(address, workers * threads)
        actor = ray.remote(num_cpus=threads)(_Worker)
        _POOL.update(key=key, actors=[actor.remote(task_config) for _ in range(workers)])
    return _POOL["actors"]


def shutdown() -> None:
    """Drop the worker pool and disconnect from Ray (stopping a cluster this process started)."""
    _POOL.update(key=None, actors=[], local_cpus=None)
    ray = require_ray()
    if ray.is_initialized():
        ray.shutdown()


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


def ray_sample(task_config: Any, policies: Sequence[Policy], conditions: Sequence[int],
               noises: Sequence[np.ndarray], workers: int, address: str | None, batch: bool,
               threads: int) -> list[SampleBatch]:
    """``sample_conditions`` on ``workers`` Ray actors; see the module docstring.

    Raises:
        whatever the first failing chunk raised (``SimulationError`` for a blow-up);
        RunError: a worker died.
    """
    ray = require_ray()
    noises = [np.asarray(noise, dtype=np.float64) for noise in noises]
    if not noises or any(noise.ndim != 3 or noise.shape[0] == 0 for noise in noises):
        raise ValueError(f"the Ray backend needs at least one rollout (N, T, dU) per entry, got "
                         f"{[noise.shape for noise in noises]}")
    pool = _pool(task_config, workers, address, threads)
    work = chunks([noise.shape[0] for noise in noises], workers)
    futures = []
    for actor, parts in zip(pool, work):
        if not parts:
            futures.append(None)
            continue
        futures.append(actor.sample.remote([policies[e] for e, _, _ in parts], [conditions[e] for e, _, _ in parts],
                                           [noises[e][a:b] for e, a, b in parts], batch, threads))
    pieces: list[list[SampleBatch]] = [[] for _ in noises]
    for parts, future in zip(work, futures):
        if future is None:
            continue
        try:
            results = ray.get(future)
        except ray.exceptions.RayTaskError as error:
            cause = getattr(error, "cause", None)
            raise (cause if isinstance(cause, Exception) else error) from None
        except ray.exceptions.RayActorError as error:
            raise RunError(f"a Ray sampling worker died: {error}") from None
        for (entry, _, _), result in zip(parts, results):
            pieces[entry].append(result)
    return [concatenate(entry) for entry in pieces]

