"""The iteration interface every algorithm (TrajOpt, MDGPS, BADMM) exposes to the runner."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from gps.policy import Policy
from gps.samples import SampleBatch


@dataclass
class IterationReport:
    """What one iteration measured, per condition where a list.

    Args:
        sample_cost: mean total cost of each condition's samples, (M,).
        metrics: further per-condition lists or scalars for ``metrics.jsonl`` (kl, kl_target, eta, ...).
        seconds: seconds spent per phase (``dynamics``, ``cstep``, ...), excluding sampling.
    """

    sample_cost: np.ndarray
    metrics: dict[str, Any] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)


class Algorithm(Protocol):
    """An algorithm keeps no hidden state: each iteration maps an explicit state to a new one."""

    def initial_state(self) -> Any:
        """The state before iteration 0 (initial controllers, empty priors)."""
        ...

    def sampling_policies(self, state: Any) -> list[Policy]:
        """The policy to roll out for each condition at the next iteration."""
        ...

    def iterate(self, state: Any, samples: list[SampleBatch], iteration: int, seed: int) -> tuple[Any, IterationReport]:
        """One iteration on this iteration's samples (one batch per condition)."""
        ...

    def state_to_checkpoint(self, state: Any) -> tuple[dict[str, np.ndarray], dict]:
        """Arrays (for ``.npz``) and JSON-ready metadata that fully describe ``state``."""
        ...

    def state_from_checkpoint(self, arrays: dict[str, np.ndarray], meta: dict) -> Any:
        """Inverse of :meth:`state_to_checkpoint`; raises ``UserError`` if they do not fit this task."""
        ...
