"""Many linear-Gaussian controllers acting on many states at once, each row exactly as its own ``act``.

A batched sampler steps every rollout of every condition together; at step t it needs
u_i = K_t x_i + k_t + L_t ε_i for each simulation i under the controller of its condition.
:class:`StackedControllers` computes all rows with one ``np.matmul`` per product. numpy's matmul
reduces each row of a stack with the same BLAS matrix-vector call (same operand strides) that
``LinearGaussianController.act`` makes for a single state, so every row is bit-identical to the
controller's own ``act`` — the property that lets a batched rollout reproduce the per-rollout
loop exactly (pinned by ``tests/test_batch_sampling.py``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from gps.controllers.linear_gaussian import LinearGaussianController
from gps.shapes import axis_size


@dataclass(frozen=True)
class StackedControllers:
    """P controllers' arrays, time-major so that one step's gains of all controllers are contiguous.

    Build with :meth:`from_controllers`.

    Args:
        K: gains, (T, P, dU, dX).
        k: offsets, (T, P, dU).
        chol: Cholesky factors of the action covariances, (T, P, dU, dU).
    """

    K: np.ndarray
    k: np.ndarray
    chol: np.ndarray

    def __post_init__(self) -> None:
        T, P, dU, dX = self.K.shape
        if self.k.shape != (T, P, dU) or self.chol.shape != (T, P, dU, dU):
            raise ValueError(f"StackedControllers: K {self.K.shape}, k {self.k.shape} and chol {self.chol.shape} "
                             "disagree")

    @classmethod
    def from_controllers(cls, controllers: Sequence[LinearGaussianController]) -> "StackedControllers":
        """Stack controllers of one T, dU and dX (each used by any number of rows)."""
        if not controllers:
            raise ValueError("StackedControllers needs at least one controller")
        shapes = {c.K.shape for c in controllers}
        if len(shapes) != 1:
            raise ValueError(f"the controllers' gains differ in shape: {sorted(shapes)}")
        return cls(K=np.ascontiguousarray(np.stack([c.K for c in controllers], axis=1)),
                   k=np.ascontiguousarray(np.stack([c.k for c in controllers], axis=1)),
                   chol=np.ascontiguousarray(np.stack([c.chol for c in controllers], axis=1)))

    T = axis_size("K", 0)

    def act(self, t: int, which: np.ndarray, x: np.ndarray, noise: np.ndarray) -> np.ndarray:
        """Row i's action K_t x_i + k_t + L_t ε_i under controller ``which[i]``.

        Args:
            t: time step.
            which: the controller of each row, ints (n,) in [0, P).
            x: states, (n, dX).
            noise: standard-normal ε, (n, dU).
        Returns:
            u, (n, dU): row i bit-identical to ``controllers[which[i]].act(t, x[i], noise[i])``.
        """
        # Gathered copies are C-contiguous like each controller's own arrays, and their transposed
        # views give matmul the strides LinearGaussianController.act gives it (see the module doc).
        gains, factors = self.K[t][which], self.chol[t][which]
        feedback = np.matmul(x[:, None, :], np.swapaxes(gains, 1, 2))[:, 0]
        exploration = np.matmul(noise[:, None, :], np.swapaxes(factors, 1, 2))[:, 0]
        return feedback + self.k[t][which] + exploration
