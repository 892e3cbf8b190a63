"""Rollout data: the state layout and batched samples."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from gps.shapes import axis_size


@dataclass(frozen=True)
class StateLayout:
    """Names the contiguous slices of the state vector x.

    Args:
        fields: ordered ``(name, size)`` pairs, e.g.
            ``(("joint_pos", 7), ("joint_vel", 7), ("ee_points", 9), ("ee_point_vel", 9))``.
    """

    fields: tuple[tuple[str, int], ...]
    _slices: Mapping[str, slice] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        slices: dict[str, slice] = {}
        start = 0
        for name, size in self.fields:
            if name in slices:
                raise ValueError(f"state layout names {name!r} twice")
            if int(size) <= 0:
                raise ValueError(f"state slice {name!r} must have a positive size, got {size}")
            slices[name] = slice(start, start + int(size))
            start += int(size)
        object.__setattr__(self, "_slices", slices)

    @property
    def dim(self) -> int:
        """Total state dimension dX."""
        return sum(int(size) for _, size in self.fields)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(name for name, _ in self.fields)

    def __getitem__(self, name: str) -> slice:
        """The slice of x holding ``name``; KeyError names the known slices."""
        try:
            return self._slices[name]
        except KeyError:
            raise KeyError(f"state layout has no slice {name!r}; it has {list(self._slices)}") from None

    def __contains__(self, name: object) -> bool:
        return name in self._slices

    def to_json(self) -> list[list]:
        return [[name, int(size)] for name, size in self.fields]

    @classmethod
    def from_json(cls, data: list) -> "StateLayout":
        return cls(tuple((str(name), int(size)) for name, size in data))


@dataclass(frozen=True)
class SampleBatch:
    """N rollouts of T steps from one condition.

    Args:
        X: states, (N, T, dX).
        U: applied (clipped) actions, (N, T, dU), in N·m for torque agents.
        noise: the standard-normal, time-smoothed noise that drove the rollout, (N, T, dU).
        layout: names the slices of x.
        ee_jacobians: Jacobians of the end-effector points (stacked xyz, metres)
            with respect to the joint angles, (N, T, 3P, dq); None if the agent has none.
        obs: observations for a global policy, (N, T, dO); None if the policy uses x.
        images: camera images, uint8 (N, T, C, H, W); None when not rendered.
    """

    X: np.ndarray
    U: np.ndarray
    noise: np.ndarray
    layout: StateLayout
    ee_jacobians: np.ndarray | None = None
    obs: np.ndarray | None = None
    images: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.X.ndim != 3 or self.U.ndim != 3:
            raise ValueError(f"X and U must be (N, T, d); got {self.X.shape} and {self.U.shape}")
        N, T, dX = self.X.shape
        if self.U.shape[:2] != (N, T):
            raise ValueError(f"U {self.U.shape} does not match X {self.X.shape}")
        if self.noise.shape != self.U.shape:
            raise ValueError(f"noise {self.noise.shape} does not match U {self.U.shape}")
        if dX != self.layout.dim:
            raise ValueError(f"X has dX={dX} but the layout has {self.layout.dim}")
        for name in ("ee_jacobians", "obs", "images"):
            arr = getattr(self, name)
            if arr is not None and arr.shape[:2] != (N, T):
                raise ValueError(f"{name} {arr.shape} does not match X {self.X.shape}")

    N = axis_size("X", 0)
    T = axis_size("X", 1)
    dX = axis_size("X", 2)
    dU = axis_size("U", 2)

    def state(self, name: str) -> np.ndarray:
        """The named slice of X, (N, T, size)."""
        return self.X[..., self.layout[name]]
