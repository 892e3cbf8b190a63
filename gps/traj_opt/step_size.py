"""Step-size adaptation for the KL bound (Berkeley GPS ``_stepadjust``), vectorised over conditions."""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np


@dataclass(frozen=True)
class StepSizeConfig:
    """Bounds of the KL step.

    Args:
        base_kl_step: KL allowed per time step at step_mult = 1 (nats).
        min_step_mult, max_step_mult: bounds of the multiplier.
        min_ratio, max_ratio: bounds of the per-iteration change of the multiplier.
    """

    base_kl_step: float = 1.0
    min_step_mult: float = 0.01
    max_step_mult: float = 10.0
    min_ratio: float = 0.1
    max_ratio: float = 5.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise TypeError(f"StepSizeConfig.{f.name} must be a float, got {value!r}")
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"StepSizeConfig.{f.name} must be finite and > 0, got {value}")
        if not self.min_step_mult <= self.max_step_mult:
            raise ValueError(f"min_step_mult {self.min_step_mult} > max_step_mult {self.max_step_mult}")
        if not self.min_ratio <= 1.0 <= self.max_ratio:
            raise ValueError(f"need min_ratio ≤ 1 ≤ max_ratio, got {self.min_ratio}, {self.max_ratio}")


def kl_target(step_mult: np.ndarray, T: int, config: StepSizeConfig) -> np.ndarray:
    """The C-step's bound on Σ_t KL: base_kl_step · step_mult · T, shape of ``step_mult``."""
    return config.base_kl_step * np.asarray(step_mult, dtype=np.float64) * T


def adapt_step_mult(step_mult: np.ndarray, previous_laplace: np.ndarray, predicted_laplace: np.ndarray,
                    actual_laplace: np.ndarray, config: StepSizeConfig) -> np.ndarray:
    """The next step multiplier from predicted versus actual improvement.

    predicted = previous − predicted_laplace (new controller, old dynamics);
    actual = previous − actual_laplace (new controller, new dynamics);
    ratio = predicted / (2 max(1e-4, predicted − actual)), clipped to [min_ratio, max_ratio];
    result = clip(ratio · step_mult, min_step_mult, max_step_mult).

    Args:
        step_mult: (M,) current multipliers.
        previous_laplace: (M,) expected cost of the previous controller under the previous dynamics.
        predicted_laplace: (M,) of the new controller under the previous dynamics.
        actual_laplace: (M,) of the new controller under the new dynamics.
    Returns:
        (M,) new multipliers.
    """
    predicted_improvement = np.asarray(previous_laplace, float) - np.asarray(predicted_laplace, float)
    actual_improvement = np.asarray(previous_laplace, float) - np.asarray(actual_laplace, float)
    ratio = predicted_improvement / (2.0 * np.maximum(1e-4, predicted_improvement - actual_improvement))
    ratio = np.clip(ratio, config.min_ratio, config.max_ratio)
    return np.clip(ratio * np.asarray(step_mult, float), config.min_step_mult, config.max_step_mult)
