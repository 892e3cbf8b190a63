"""Sizes read off the arrays of a value (a controller's T, a batch's N): one line each instead of a property."""

from __future__ import annotations


def axis_size(array: str, axis: int) -> property:
    """A read-only property: the length of axis ``axis`` of the attribute ``array``.

    For example ``T = axis_size("K", 0)`` on a controller whose gains ``K`` are (T, dU, dX).
    """
    return property(lambda self: getattr(self, array).shape[axis], doc=f"{array}.shape[{axis}]")
