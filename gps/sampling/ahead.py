"""A run's sampler seen by iteration: each iteration's rollouts with their noise, and the next
iteration's submitted as soon as the algorithm announced their policies, to run while this one
finishes. The samples are the same either way (the noise depends only on the iteration).

Rollouts are submitted ahead with ``sampling.overlap``, a sampler that runs requests elsewhere (a
worker process, Ray actors) and an algorithm that announces its next sampling policies early
(``announces_sampling``): iteration i + 1's rollouts then run while iteration i finishes (its
S-step). An iteration's seconds are then: ``sampling``, what iteration i + 1 still waited for its
samples (0 if they were ready); ``sampling_background``, the worker's wall time for them (hidden in
iteration i's phases, mostly ``sstep``, which it slows where cores are short); ``rendering``, the
worker's part of that for camera images. The iterations' ``total`` still add up to the run's time.

The global policy's noiseless rollouts (``policy_eval``) then run in this process (``here``), beside
the rollouts submitted ahead rather than queued behind them on the worker: the same rollouts, on
the same code, as the worker's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from gps.samples import SampleBatch
from gps.sampling.base import Sampler


@dataclass
class IterationRollouts:
    """The run's sampler, with the next iteration's rollouts submitted as soon as the algorithm
    announced their policies (when ``ahead``)."""

    sampler: Sampler
    noises: Callable[[int, int], list[np.ndarray]]  # (iteration, conditions) -> (N, T, dU) each
    shape: tuple[int, int]  # (T, dU): episode steps, action size
    ahead: bool
    here: Sampler | None = None  # a sampler in this process for the noiseless rollouts (with ``ahead``)
    announced: list | None = None  # the policies the rollouts submitted ahead follow
    collected: tuple | Exception | None = None  # their result, once collected

    def sample(self, policies: list, iteration: int) -> tuple[list[SampleBatch], dict[str, float]]:
        """Iteration ``iteration``'s rollouts of ``policies`` (one per condition): those submitted ahead
        if they follow the very same policies, else rolled out now. The seconds are the sampler's
        ``sampling_background`` (rollouts submitted ahead) and ``rendering`` (if any)."""
        early = self._take(policies)
        if early is None:
            self.sampler.submit(policies, list(range(len(policies))), self.noises(iteration, len(policies)))
        samples, measured = early if early is not None else self.sampler.result()
        seconds = {"sampling_background": measured["sampling_background"]} if early is not None else {}
        if measured.get("rendering", 0.0) > 0:  # part of sampling, or of sampling_background
            seconds["rendering"] = measured["rendering"]
        return samples, seconds

    def submit_ahead(self, policies: list, iteration: int) -> None:
        self.sampler.submit(policies, list(range(len(policies))), self.noises(iteration, len(policies)))
        self.announced, self.collected = list(policies), None

    def noiseless(self, policies: list) -> list[SampleBatch]:
        """One noiseless rollout of ``policies[m]`` from condition m each: on ``here`` while the rollouts
        submitted ahead run, else on the run's sampler after collecting them (a sampler takes one
        request at a time)."""
        noise = np.zeros((1, *self.shape))
        if self.here is None:
            self._collect()
        sampler = self.sampler if self.here is None else self.here
        return sampler.sample(policies, list(range(len(policies))), [noise] * len(policies))

    def _collect(self) -> None:
        """Wait for the rollouts submitted ahead, keeping them for their iteration (a failure is kept
        too, and raised there, where sampling in order would raise it)."""
        if self.announced is not None and self.collected is None:
            try:
                self.collected = self.sampler.result()
            except Exception as error:  # noqa: BLE001 - re-raised by _take()
                self.collected = error

    def _take(self, policies: list) -> tuple | None:
        """The rollouts submitted ahead if they follow ``policies`` (the very objects); None if none
        were submitted or the policies changed after they were announced (the samples are dropped)."""
        if self.announced is None:
            return None
        self._collect()
        announced, collected = self.announced, self.collected
        self.announced, self.collected = None, None
        if len(announced) != len(policies) or any(a is not b for a, b in zip(announced, policies)):
            return None
        if isinstance(collected, Exception):
            raise collected
        return collected
