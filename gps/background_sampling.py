"""The next iteration's rollouts in a worker process while this iteration finishes (``sampling.overlap``).

In off-policy MDGPS the samples of iteration i + 1 come from the local controllers of C-step i, which
the S-step of iteration i does not change; the algorithm hands them over as soon as they are final
(``ready`` of ``iterate``, see :class:`gps.algorithms.base.Algorithm`) and the runner starts the
rollouts here, on the other core, while the S-step trains. A process, not a thread: the rollout loop
is many short Python and C calls, and under the GIL a thread beside the S-step's torch thread ran at
about half speed (the S-step barely slower, so the two overlapped little).

The worker builds its own agent from the task config (``task_config.build().agent``, as a Ray worker
does) and rolls out through :func:`gps.sampling.sample_conditions` with one BLAS thread, as the
runner does; the driver draws the noise from the iteration's own streams. A rollout depends only on
its policy, condition and noise and the simulator is deterministic, so the samples are bit-identical
to sampling in the driver. A failure (a ``SimulationError``) is raised in the driver when it asks
for the samples, where the sequential run would have raised it.

The worker starts at the first request and lives until :meth:`BackgroundSampler.close`; it ignores
SIGINT (the driver's interrupt handling closes it) and exits when the driver's end of the pipe closes.
"""

from __future__ import annotations

import multiprocessing
import pickle
import signal
import time
from typing import Any, Sequence

import numpy as np

from gps.errors import RunError
from gps.policy import Policy
from gps.samples import SampleBatch
from gps.sampling import SamplingConfig, sample_conditions

_CLOSE_SECONDS = 10.0  # how long close() waits for the worker to exit before terminating it


def _serve(connection, task_config: Any, config: SamplingConfig) -> None:
    """The worker's loop: build the agent, then answer ``(policies, conditions, noises)`` requests with
    ``("ok", batches, seconds)`` or ``("error", exception)``; stop at ``None`` or a closed pipe."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from threadpoolctl import threadpool_limits

    try:
        agent: Any = task_config.build().agent
    except Exception as error:  # reported at the first request, raised where sampling would raise it
        agent = error
    while True:
        try:
            request = connection.recv()
        except (EOFError, OSError):
            return
        if request is None:
            return
        policies, conditions, noises = request
        try:
            if isinstance(agent, Exception):
                raise agent
            rendering_before = getattr(agent, "rendering_seconds", 0.0)
            clock = time.perf_counter()
            with threadpool_limits(limits=1, user_api="blas"):
                batches = sample_conditions(agent, policies, conditions, noises, config, task_config)
            seconds = {"sampling_background": time.perf_counter() - clock,
                       "rendering": getattr(agent, "rendering_seconds", 0.0) - rendering_before}
            reply: tuple = ("ok", batches, seconds)
        except Exception as error:
            reply = ("error", error)
        try:
            try:
                connection.send(reply)
            except (pickle.PicklingError, TypeError, AttributeError):  # an exception that does not pickle
                connection.send(("error", RunError(f"background sampling failed: {reply[1]!r}")))
        except OSError:  # the driver has gone
            return


class BackgroundSampler:
    """One :func:`~gps.sampling.sample_conditions` call at a time, in a worker process of its own.

    Args:
        task_config: the config that built the driver's task (picklable; the worker builds it again).
        config: the run's sampling settings; only the local backend is run in the background.
    """

    def __init__(self, task_config: Any, config: SamplingConfig) -> None:
        if config.backend != "local":
            raise ValueError(f"background sampling runs the local backend only, got {config.backend!r}")
        self.task_config = task_config
        self.config = config
        self._process = None
        self._connection = None
        self._pending = False

    @property
    def pending(self) -> bool:
        """Whether a submitted request has not been collected yet."""
        return self._pending

    def submit(self, policies: Sequence[Policy], conditions: Sequence[int], noises: Sequence[np.ndarray]) -> None:
        """Start rolling out ``policies[i]`` from ``conditions[i]`` with ``noises[i]`` (N_i, T, dU); returns at once."""
        if self._pending:
            raise RuntimeError("a background sampling request is still pending; collect it with result() first")
        if self._process is None:
            context = multiprocessing.get_context("spawn")  # no fork of torch's or OpenGL's threads
            self._connection, child = context.Pipe()
            self._process = context.Process(target=_serve, args=(child, self.task_config, self.config),
                                            name="gps-background-sampling", daemon=True)
            self._process.start()
            child.close()
        self._connection.send((list(policies), list(conditions), [np.asarray(n, dtype=np.float64) for n in noises]))
        self._pending = True

    def result(self) -> tuple[list[SampleBatch], dict[str, float]]:
        """Wait for the submitted rollouts.

        Returns:
            the SampleBatches, as ``sample_conditions`` in this process would give them, and the
            worker's seconds: ``sampling_background`` (its rollouts, wall) and ``rendering`` (their
            camera images; 0 without a camera).
        Raises:
            what the rollouts raised (``SimulationError`` for a blow-up); RunError: the worker died.
        """
        if not self._pending:
            raise RuntimeError("no background sampling request is pending")
        self._pending = False
        try:
            reply = self._connection.recv()
        except (EOFError, OSError):
            code = self._process.exitcode if self._process is not None else None
            self.close()
            raise RunError(f"the background sampling process died (exit code {code}); "
                           "set sampling.overlap=false to sample in the driver") from None
        if reply[0] == "error":
            raise reply[1]
        return reply[1], reply[2]

    def close(self) -> None:
        """Stop the worker, discarding a pending request's rollouts; safe to call twice."""
        process, connection, pending = self._process, self._connection, self._pending
        self._process, self._connection, self._pending = None, None, False
        if process is None:
            return
        if not pending:
            try:
                connection.send(None)
            except (OSError, ValueError):
                pending = True
        connection.close()
        if not pending:
            process.join(_CLOSE_SECONDS)
        if process.is_alive():
            process.terminate()
            process.join()
