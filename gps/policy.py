"""The policy protocol an agent rolls out."""

from __future__ import annotations

from typing import Mapping, Protocol

import numpy as np


class Policy(Protocol):
    """Anything an agent can roll out: a local controller or a global policy."""

    def act(self, t: int, x: np.ndarray, noise: np.ndarray,
            observation: Mapping[str, np.ndarray] | None = None) -> np.ndarray:
        """Action at step t, (dU,), from state x (dX,), standard-normal noise (dU,) and the agent's
        observation of that step when it has one — for a camera agent
        ``{"image": uint8 (3, H, W), "state": (dS,)}`` (views: do not modify)."""
        ...
