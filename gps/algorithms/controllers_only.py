"""What algorithms whose whole state is the local controllers (PI², PILQR) share.

Such an algorithm keeps nothing between iterations but the local-controller layer's state
(:class:`~gps.algorithms.local_controllers.LocalControllerState`: controllers, η, step
multipliers, dynamics priors) and, where it judges its steps by their samples as TrajOpt does, how
the last step's reference did on its own (:class:`~gps.algorithms.traj_opt.ReferenceSamples`); it
samples those controllers and checkpoints that state alone; only ``iterate`` is its own.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gps.algorithms.checkpoint import read_state, write_state
from gps.algorithms.local_controllers import LocalControllers, LocalControllerState
from gps.algorithms.traj_opt import ReferenceSamples, reference_samples_from_arrays, reference_samples_to_arrays
from gps.task import Task


@dataclass(frozen=True)
class ControllersState:
    """The state between iterations: the local controllers (``local.last.reference``: the ones the last
    update started from) and, for an algorithm that rejects steps, how that reference did on its
    samples (None otherwise, and before the first update)."""

    local: LocalControllerState
    reference_samples: ReferenceSamples | None = None


class ControllersOnlyAlgorithm:
    """Base of an algorithm on the local-controller layer alone: a subclass sets ``name`` and
    ``config_class`` (a config with a ``local`` field) and writes ``iterate``."""

    name: str
    config_class: type

    def __init__(self, config: Any, task: Task) -> None:
        self.config = config
        self.task = task
        self.local = LocalControllers(config.local, task)

    def initial_state(self) -> ControllersState:
        return ControllersState(local=self.local.initial_state())

    def sampling_policies(self, state: ControllersState):
        return list(state.local.controllers)

    def save_checkpoint(self, state: ControllersState, folder: Path) -> None:
        """``local/…`` arrays, and ``reference_samples/…`` (TrajOpt's) where the state has them."""
        arrays, meta = self.local.to_arrays(state.local)
        if state.reference_samples is not None:
            arrays.update(reference_samples_to_arrays(state.reference_samples))
        write_state(folder, self.name, arrays, {"local": meta})

    def load_checkpoint(self, folder: Path) -> ControllersState:
        arrays, meta = read_state(folder, self.name)
        reference_samples = None
        if "reference_samples/cost" in arrays:
            reference_samples = reference_samples_from_arrays(arrays, self.task.agent.n_conditions)
        return ControllersState(local=self.local.from_arrays(arrays, meta.get("local")),
                                reference_samples=reference_samples)
