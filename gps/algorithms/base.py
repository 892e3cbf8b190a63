"""The interface every algorithm exposes to the runner, ``gps eval`` and ``gps export``.

Two bases implement it: :class:`~gps.algorithms.local_algorithm.LocalControllerAlgorithm` (TrajOpt,
PI², PILQR) and :class:`~gps.algorithms.global_policy.GlobalPolicyAlgorithm` (MDGPS, BADMM,
PILQR-MDGPS), which extends it; the first holds the defaults of the optional members.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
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
    """An algorithm keeps no hidden state: each iteration maps an explicit state to a new one.

    ``name`` is its registry name (also stamped in its checkpoints), ``config_class`` the frozen
    dataclass it is built from (which nests a :class:`~gps.algorithms.local_controllers.LocalControllerConfig`
    as ``local``).
    """

    name: str
    config_class: type
    #: What an iteration does after sampling, for the progress display: e.g. ``"dynamics, C-step"``.
    phases: str
    #: Whether ``iterate`` takes ``ready`` (see there); False by default.
    announces_sampling: bool
    #: Whether the algorithm trains a global policy besides its local controllers; False by default.
    trains_global_policy: bool

    def initial_state(self) -> Any:
        """The state before iteration 0 (initial controllers, empty priors)."""
        ...

    def sampling_policies(self, state: Any) -> list[Policy]:
        """The policy to roll out for each condition at the next iteration."""
        ...

    def iterate(self, state: Any, samples: list[SampleBatch], iteration: int, seed: int) -> tuple[Any, IterationReport]:
        """One iteration on this iteration's samples (one batch per condition).

        An algorithm whose class sets ``announces_sampling = True`` also takes ``ready``, a callable
        or None: it calls ``ready(policies)`` once, as soon as ``sampling_policies(new_state)`` are
        final, when that is before the end of the iteration (MDGPS off-policy: after the C-step), or
        not at all. The runner then rolls the next iteration out while the iteration finishes
        (``sampling.overlap``), and samples again itself if the new state's policies are not those.
        """
        ...

    def global_policy(self, state: Any) -> Policy | None:
        """The trained global policy as the agent rolls it out (the runner evaluates it after each
        iteration); None before it is trained, and always for an algorithm without one."""
        ...

    def load_policy(self, folder: Path) -> Policy:
        """The global policy saved in the checkpoint ``folder``, as the agent rolls it out, its network
        as ``.policy``; a ``UserError`` for an algorithm without one, or a missing or corrupt file."""
        ...

    def save_checkpoint(self, state: Any, folder: Path) -> None:
        """Write everything that describes ``state`` into the (new, empty) ``folder``: plain-array
        ``.npz`` and JSON, networks as safetensors — never pickle."""
        ...

    def load_checkpoint(self, folder: Path) -> Any:
        """Inverse of :meth:`save_checkpoint`; raises ``UserError`` if the files are missing,
        corrupt, or do not fit this task."""
        ...
