"""The one interface every sampling backend has: ``submit`` rollouts, collect their ``result``, ``close``.

Modelled on Stable-Baselines3's ``VecEnv`` (``step_async`` / ``step_wait``): the caller hands over
an iteration's rollouts — policy i from condition i with noise i, (N_i, T, dU) — and later asks for
the samples. A backend may start the work at ``submit`` (a worker process, Ray actors) or run it at
``result`` (this process); either way the samples are those of
``[agent.sample(p, c, e) for p, c, e in zip(policies, conditions, noises)]`` bit for bit, so the
caller never needs to know which backend it holds. One request is outstanding at a time.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Protocol, Sequence, runtime_checkable

import numpy as np

from gps.policy import Policy
from gps.samples import SampleBatch

#: A request: the policies, their conditions and their noise arrays (N_i, T, dU), one entry each.
Request = tuple[list[Policy], list[int], list[np.ndarray]]


@runtime_checkable
class SamplesMany(Protocol):
    """An agent that rolls out several conditions' policies in one call, with the samples that
    ``[agent.sample(p, c, e) for p, c, e in zip(policies, conditions, noises)]`` would give."""

    def sample_many(self, policies: Sequence[Policy], conditions: Sequence[int], noises: Sequence[np.ndarray],
                    threads: int = 1) -> list[SampleBatch]:
        ...


class Sampler(ABC):
    """Rolls out requests, one at a time: ``submit`` → ``result`` (→ ``submit`` …) → ``close``.

    Subclasses implement :meth:`_start` (take the request; may begin the work) and :meth:`_finish`
    (the samples of the request taken last, and the seconds the backend measured for them).

    Attributes:
        runs_elsewhere: whether a submitted request runs outside this process (a worker process, Ray
            actors) while the caller goes on, so that submitting early hides its time; False for a
            backend that does the work in ``result``.
    """

    runs_elsewhere: bool = False

    def __init__(self) -> None:
        self._pending = False

    @property
    def pending(self) -> bool:
        """Whether a submitted request has not been collected yet."""
        return self._pending

    def submit(self, policies: Sequence[Policy], conditions: Sequence[int], noises: Sequence[np.ndarray]) -> None:
        """Hand over the rollouts of ``policies[i]`` from ``conditions[i]`` with ``noises[i]`` (N_i, T, dU)."""
        if self._pending:
            raise RuntimeError("a sampling request is still pending; collect it with result() first")
        if not len(policies) == len(conditions) == len(noises):
            raise ValueError(f"a sampling request needs one policy and one noise array per condition, got "
                             f"{len(policies)} policies, {len(conditions)} conditions and {len(noises)} noises")
        self._start((list(policies), [int(c) for c in conditions], [np.asarray(n, dtype=np.float64) for n in noises]))
        self._pending = True

    def result(self) -> tuple[list[SampleBatch], dict[str, float]]:
        """Wait for the submitted rollouts.

        Returns:
            one SampleBatch per entry, in order, and the seconds the backend measured for them by
            phase (e.g. ``rendering``: their camera images; a backend that measures nothing: {}).
        Raises:
            what the rollouts raised (``SimulationError`` for a blow-up), as the per-rollout loop in
            this process would raise it first; ``RunError`` if a worker died.
        """
        if not self._pending:
            raise RuntimeError("no sampling request is pending")
        self._pending = False
        return self._finish()

    def sample(self, policies: Sequence[Policy], conditions: Sequence[int],
               noises: Sequence[np.ndarray]) -> list[SampleBatch]:
        """``submit`` then ``result``: the samples alone."""
        self.submit(policies, conditions, noises)
        return self.result()[0]

    def close(self) -> None:
        """Release the backend's workers, discarding a pending request; safe to call twice."""
        self._pending = False

    def __enter__(self) -> "Sampler":
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    @abstractmethod
    def _start(self, request: Request) -> None:
        ...

    @abstractmethod
    def _finish(self) -> tuple[list[SampleBatch], dict[str, float]]:
        ...
