"""Time ramps: per-step weights that shape a cost over the horizon."""

from __future__ import annotations

import numpy as np

RAMP_MODES = ("constant", "linear", "quadratic", "final_only")


def ramp_weights(mode: str, T: int, final_weight: float = 1.0) -> np.ndarray:
    """Per-step cost weights, (T,), with the last step's weight multiplied by ``final_weight``.

    As in the Berkeley GPS code: ``constant`` is 1, ``linear`` is (t+1)/T,
    ``quadratic`` is ((t+1)/T)², ``final_only`` is 0 except 1 at t = T-1.

    Args:
        mode: one of ``RAMP_MODES``.
        T: number of time steps, >= 1.
        final_weight: multiplier on the last step's weight.
    """
    if mode not in RAMP_MODES:
        raise ValueError(f"ramp mode must be one of {list(RAMP_MODES)}, got {mode!r}")
    if isinstance(T, bool) or int(T) != T or T < 1:
        raise ValueError(f"ramp T must be a positive integer, got {T!r}")
    T = int(T)
    progress = np.arange(1, T + 1, dtype=float) / T
    if mode == "constant":
        weights = np.ones(T)
    elif mode == "linear":
        weights = progress
    elif mode == "quadratic":
        weights = progress**2
    else:
        weights = np.zeros(T)
        weights[-1] = 1.0
    weights[-1] *= float(final_weight)
    return weights
