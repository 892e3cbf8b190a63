"""The policy protocol an agent rolls out."""

from __future__ import annotations

from typing import Protocol

import numpy as np


class Policy(Protocol):
    """Anything an agent can roll out: a local controller or a global policy."""

    def act(self, t: int, x: np.ndarray, noise: np.ndarray, observation: np.ndarray | None = None) -> np.ndarray:
        """Action at step t, (dU,), from state x (dX,), standard-normal noise (dU,) and,
        for global policies, the observation of that step (dO,)."""
        ...
