"""Range checks for configurations and arguments: each raises one error that names what is wrong.

Types are :mod:`gps.config`'s job (every :class:`gps.config.Config` checks its fields' types when it
is built); what a type cannot say (a learning rate is positive, a probability at most 1, one bound
below another) a config's ``__post_init__`` states here. Configuration errors are
:class:`gps.errors.ConfigError`; the argument checks at the end (a condition index, an array's
shape) guard calls, not configurations, and raise ``IndexError`` and ``ValueError``.
"""

from __future__ import annotations

from typing import Collection

import numpy as np

from gps.errors import ConfigError


def require(condition: bool, message: str) -> None:
    """Raise :class:`ConfigError` with ``message`` (the field and what it must be) unless ``condition``."""
    if not condition:
        raise ConfigError(message)


def positive(where: str, value: float | int | None) -> None:
    """``value`` > 0 (None passes: an optional field left unset)."""
    if value is not None and not value > 0:
        raise ConfigError(f"{where} must be > 0, got {value!r}")


def non_negative(where: str, value: float | int | None) -> None:
    """``value`` ≥ 0 (None passes)."""
    if value is not None and not value >= 0:
        raise ConfigError(f"{where} must be >= 0, got {value!r}")


def fraction(where: str, value: float, *, open_low: bool = True) -> None:
    """``value`` in (0, 1], or [0, 1] with ``open_low=False``."""
    low_ok = value > 0 if open_low else value >= 0
    if not (low_ok and value <= 1):
        raise ConfigError(f"{where} must be in {'(' if open_low else '['}0, 1], got {value!r}")


def one_of(where: str, value: object, options: Collection[object]) -> None:
    """``value`` is one of ``options``."""
    if value not in options:
        raise ConfigError(f"{where} must be one of {list(options)}, got {value!r}")


def not_empty(where: str, value: Collection[object]) -> None:
    """``value`` has at least one entry."""
    if len(value) == 0:
        raise ConfigError(f"{where} must not be empty")


def distinct(where: str, names: Collection[object]) -> None:
    """No entry of ``names`` appears twice."""
    if len(set(names)) != len(names):
        raise ConfigError(f"{where} names an entry twice: {tuple(names)}")


def condition_index(condition: int, n_conditions: int) -> None:
    """Raise ``IndexError`` unless 0 ≤ ``condition`` < ``n_conditions``."""
    if not 0 <= condition < n_conditions:
        raise IndexError(f"condition {condition} out of range; the agent has {n_conditions}")


def shapes(owner: str, expected: dict[str, tuple[np.ndarray | None, tuple[int, ...]]]) -> None:
    """Raise ``ValueError`` naming the first array whose shape is not the one given.

    Args:
        owner: what holds the arrays, for the message (e.g. ``"dynamics"``).
        expected: name → (array or None to skip, expected shape).
    """
    for name, (array, shape) in expected.items():
        if array is not None and array.shape != shape:
            raise ValueError(f"{owner} {name} has shape {array.shape}, expected {shape}")


def batch_array(name: str, array: np.ndarray, trailing: tuple[int, ...]) -> np.ndarray:
    """``array`` as float64 (N, *trailing) for any N; ``ValueError`` naming ``name`` otherwise."""
    array = np.asarray(array, dtype=np.float64)
    if array.ndim != 1 + len(trailing) or array.shape[1:] != trailing:
        raise ValueError(f"{name} must be (N, {', '.join(map(str, trailing))}), got {array.shape}")
    return array
