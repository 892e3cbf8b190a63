"""Rollouts in a worker process of their own (``sampling.overlap``): the sampler that lets the next
iteration's rollouts run while this one finishes.

In off-policy MDGPS the samples of iteration i + 1 come from the local controllers of C-step i, which
the S-step of iteration i does not change; the algorithm hands them over as soon as they are final
(``ready`` of ``iterate``, see :class:`gps.algorithms.base.Algorithm`) and the runner submits them
here at once, so that they run on the other core while the S-step trains. A process, not a thread:
the rollout loop is many short Python and C calls, and under the GIL a thread beside the S-step's
torch thread ran at about half speed (the S-step barely slower, so the two overlapped little).

The worker builds its own agent from the task config (``task_config.build().agent``, as a Ray worker
does) and rolls out as :class:`~gps.sampling.LocalSampler` does, single-threaded (one BLAS and one
torch thread) as the runner is; the driver draws the noise from the iteration's own streams. A
rollout depends only on its policy, condition and noise and the simulator is deterministic, so the
samples are bit-identical to sampling in the driver. A failure (a ``SimulationError``) is raised in
the driver when it asks for the samples, where the sequential run would have raised it.

The worker starts at the first request and lives until :meth:`BackgroundSampler.close`; it ignores
SIGINT (the driver's interrupt handling closes it) and exits when the driver's end of the pipe closes.
"""

from __future__ import annotations

import multiprocessing
import pickle
import signal
import time
from typing import Any

from gps.errors import RunError
from gps.samples import SampleBatch
from gps.sampling.base import Request, Sampler
from gps.sampling.config import SamplingConfig
from gps.sampling.local import LocalSampler

_CLOSE_SECONDS = 10.0  # how long close() waits for the worker to exit before terminating it


def _serve(connection, task_config: Any, config: SamplingConfig) -> None:
    """The worker's loop: build the agent, then answer ``(policies, conditions, noises)`` requests with
    ``("ok", batches, seconds)`` or ``("error", exception)``; stop at ``None`` or a closed pipe."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from gps.threads import single_threaded

    try:
        sampler: Any = LocalSampler(task_config.build().agent, config)
    except Exception as error:  # reported at the first request, raised where sampling would raise it
        sampler = error
    while True:
        try:
            request = connection.recv()
        except (EOFError, OSError):
            return
        if request is None:
            return
        try:
            if isinstance(sampler, Exception):
                raise sampler
            clock = time.perf_counter()
            with single_threaded():  # as the runner samples in the driver
                sampler.submit(*request)
                batches, seconds = sampler.result()
            reply: tuple = ("ok", batches, {"sampling_background": time.perf_counter() - clock, **seconds})
        except Exception as error:
            reply = ("error", error)
        try:
            try:
                connection.send(reply)
            except (pickle.PicklingError, TypeError, AttributeError):  # an exception that does not pickle
                connection.send(("error", RunError(f"background sampling failed: {reply[1]!r}")))
        except OSError:  # the driver has gone
            return


class BackgroundSampler(Sampler):
    """Each request rolled out in a worker process, begun at ``submit``.

    Args:
        task_config: the config that built the driver's task (picklable; the worker builds it again).
        config: the run's sampling settings (``batch`` and ``threads`` apply in the worker); the
            local backend only.
    """

    runs_elsewhere = True

    def __init__(self, task_config: Any, config: SamplingConfig) -> None:
        if config.backend != "local":
            raise ValueError(f"background sampling runs the local backend only, got {config.backend!r}")
        super().__init__()
        self.task_config = task_config
        self.config = config
        self._process = None
        self._connection = None

    def _start(self, request: Request) -> None:
        if self._process is None:
            context = multiprocessing.get_context("spawn")  # no fork of torch's or OpenGL's threads
            self._connection, child = context.Pipe()
            self._process = context.Process(target=_serve, args=(child, self.task_config, self.config),
                                            name="gps-background-sampling", daemon=True)
            self._process.start()
            child.close()
        self._connection.send(request)

    def _finish(self) -> tuple[list[SampleBatch], dict[str, float]]:
        """The samples, and the worker's seconds: ``sampling_background`` (its rollouts, wall) and,
        with a camera, ``rendering`` (their images, part of it)."""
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
        process, connection, pending = self._process, self._connection, self.pending
        self._process, self._connection = None, None
        super().close()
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
