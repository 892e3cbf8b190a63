"""The first of the two algorithm bases: an algorithm on the local-controller layer alone (TrajOpt,
PI², PILQR). :class:`~gps.algorithms.global_policy.GlobalPolicyAlgorithm` (MDGPS, BADMM,
PILQR-MDGPS) extends it with a global policy.

Such an algorithm keeps nothing between iterations but the local-controller layer's state
(:class:`~gps.algorithms.local_controllers.LocalControllerState`: controllers, η, step
multipliers, dynamics priors) and, where it judges its steps by their samples as TrajOpt does, how
the last step's reference did on its own (:class:`ReferenceSamples`); it samples those controllers
and checkpoints that state alone; only ``iterate`` is its own. The base also holds the defaults of
the :class:`~gps.algorithms.base.Algorithm` protocol's optional part: no global policy, nothing
announced early.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gps.algorithms.checkpoint import read_state, stored_array, write_state
from gps.algorithms.local_controllers import LocalControllers, LocalControllerState
from gps.errors import UserError
from gps.policy import Policy
from gps.task import Task
from gps.traj_opt.step_size import StepSizeConfig, rejected_steps


@dataclass(frozen=True)
class ReferenceSamples:
    """How the last C-step's reference controllers did on their own samples, per condition: what step
    rejection compares the next samples with.

    Args:
        cost: (M,) mean total cost of the reference controllers' samples.
        cost_se: (M,) its standard error.
        restarted: (M,) bool, conditions whose last iteration restarted exploration instead of a C-step
            (their next step is neither adapted nor judged).
    """

    cost: np.ndarray
    cost_se: np.ndarray
    restarted: np.ndarray

    def rejected(self, sample_cost: np.ndarray, sample_cost_se: np.ndarray, step_size: StepSizeConfig) -> np.ndarray:
        """(M,) bool: the conditions whose new samples (mean cost and its standard error) are significantly
        worse than these (:func:`gps.traj_opt.step_size.rejected_steps`); a ``restarted`` one is never."""
        return rejected_steps(sample_cost, sample_cost_se, self.cost, self.cost_se, step_size) & ~self.restarted


def reference_samples_to_arrays(reference: ReferenceSamples) -> dict[str, np.ndarray]:
    """The ``reference_samples/…`` checkpoint arrays of ``reference``."""
    return {"reference_samples/cost": np.asarray(reference.cost, dtype=np.float64),
            "reference_samples/cost_se": np.asarray(reference.cost_se, dtype=np.float64),
            "reference_samples/restarted": np.asarray(reference.restarted, dtype=bool)}


def reference_samples_from_arrays(arrays: dict[str, np.ndarray], M: int) -> ReferenceSamples:
    """What :func:`reference_samples_to_arrays` wrote, checked to have M conditions; a missing or malformed
    array is a ``UserError``."""
    restarted = stored_array(arrays, "reference_samples/restarted", (M,))
    if restarted.dtype != bool:
        raise UserError("checkpoint array 'reference_samples/restarted' is not boolean")
    return ReferenceSamples(cost=stored_array(arrays, "reference_samples/cost", (M,)),
                            cost_se=stored_array(arrays, "reference_samples/cost_se", (M,)), restarted=restarted)


@dataclass(frozen=True)
class ControllersState:
    """The state between iterations (a value, replaced each iteration).

    Args:
        local: the local controllers; ``local.last.reference`` is the reference the last C-step
            started from (the controllers sampled at the last iteration, or the ones kept when its
            step was rejected).
        reference_samples: how that reference did on its samples, for an algorithm that rejects
            steps; None otherwise, and before the first update.
    """

    local: LocalControllerState
    reference_samples: ReferenceSamples | None = None


class LocalControllerAlgorithm:
    """Base of an algorithm on the local-controller layer alone: a subclass sets ``name``,
    ``config_class`` (a config with a ``local`` field) and ``phases``, and writes ``iterate``."""

    name: str
    config_class: type
    phases: str
    #: Whether ``iterate`` takes ``ready`` and announces the next sampling policies through it early.
    announces_sampling = False
    #: Whether the algorithm trains a global policy (:meth:`global_policy`, :meth:`load_policy`).
    trains_global_policy = False

    def __init__(self, config: Any, task: Task) -> None:
        self.config = config
        self.task = task
        self.n_conditions = task.agent.n_conditions
        self.local = LocalControllers(config.local, task)

    def initial_state(self) -> ControllersState:
        return ControllersState(local=self.local.initial_state())

    def sampling_policies(self, state) -> list[Policy]:
        return list(state.local.controllers)

    def global_policy(self, state) -> Policy | None:
        """The trained global policy as the agent rolls it out; None (there is none)."""
        return None

    def load_policy(self, folder: Path) -> Policy:
        """The global policy saved in the checkpoint ``folder``; a ``UserError`` here (there is none)."""
        raise UserError(f"algorithm {self.name!r} trains no global policy")

    def save_checkpoint(self, state: ControllersState, folder: Path) -> None:
        write_state(folder, self.name, *self.state_to_arrays(state))

    def load_checkpoint(self, folder: Path) -> ControllersState:
        return self.state_from_arrays(*read_state(folder, self.name))

    def state_to_arrays(self, state: ControllersState) -> tuple[dict[str, np.ndarray], dict]:
        """The local controllers' arrays (``local/…``), the reference samples' (``reference_samples/…``)
        where the state has them, and the metadata."""
        arrays, meta = self.local.to_arrays(state.local)
        if state.reference_samples is not None:
            arrays.update(reference_samples_to_arrays(state.reference_samples))
        return arrays, {"local": meta}

    def state_from_arrays(self, arrays: dict[str, np.ndarray], meta: dict) -> ControllersState:
        reference_samples = None
        if "reference_samples/cost" in arrays:
            reference_samples = reference_samples_from_arrays(arrays, self.n_conditions)
        return ControllersState(local=self.local.from_arrays(arrays, meta.get("local")),
                                reference_samples=reference_samples)
