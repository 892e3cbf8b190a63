"""Step-size adaptation for the KL bound (Berkeley GPS ``_stepadjust``), vectorised over conditions."""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from gps.checks import positive, require
from gps.config import Config


@dataclass(frozen=True)
class StepSizeConfig(Config):
    """Bounds of the KL step.

    Args:
        base_kl_step: KL allowed per time step at step_mult = 1 (nats).
        min_step_mult, max_step_mult: bounds of the multiplier.
        min_ratio, max_ratio: bounds of the per-iteration change of the multiplier.
        max_cost_increase: a C-step whose controller's samples cost more than its reference's
            samples by this fraction (of |reference cost|), and significantly so, is rejected
            (:func:`rejected_steps`).
        rejection_z: "significantly": by more than this many standard errors of the difference.
        restart_step_mult: a condition whose multiplier has fallen to this (the models keep promising
            more than the samples deliver) restarts: its controller is sampled again with the initial
            exploration added to its covariance, at the initial multiplier. Below ``min_step_mult``:
            never.
    """

    base_kl_step: float = 1.0
    min_step_mult: float = 0.01
    max_step_mult: float = 10.0
    min_ratio: float = 0.1
    max_ratio: float = 5.0
    max_cost_increase: float = 0.1
    rejection_z: float = 2.0
    restart_step_mult: float = 0.1

    def __post_init__(self) -> None:
        super().__post_init__()
        for f in fields(self):
            positive(f"StepSizeConfig.{f.name}", getattr(self, f.name))
        require(self.min_step_mult <= self.max_step_mult,
                f"min_step_mult {self.min_step_mult} > max_step_mult {self.max_step_mult}")
        require(self.min_ratio <= 1.0 <= self.max_ratio,
                f"need min_ratio ≤ 1 ≤ max_ratio, got {self.min_ratio}, {self.max_ratio}")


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


def rejected_steps(sample_cost: np.ndarray, sample_cost_se: np.ndarray, reference_cost: np.ndarray | None,
                   reference_cost_se: np.ndarray | None, config: StepSizeConfig) -> np.ndarray:
    """Per condition (M,) bool: did the last C-step make the real system worse? Then it is rejected.

    The step adaptation judges a C-step by the fitted models alone (Laplace estimates), so a step
    that looked good on a model that was wrong is only rescaled: its controller is kept and the next
    C-step starts from it, wherever it took the arm. A trust region rejects such a step instead: the
    next C-step starts again from the reference controller, on the model and cost it was solved on,
    with a smaller bound (:func:`rejected_step_mult`). A handful of noisy samples estimate each mean
    cost, so the increase must exceed both ``max_cost_increase`` · |reference cost| and
    ``rejection_z`` standard errors of the difference: a tiny step whose samples were merely unluckier
    than its reference's is not a failure.

    Args:
        sample_cost, sample_cost_se: (M,) mean total cost of the samples of the controllers the last
            C-step produced, and its standard error.
        reference_cost, reference_cost_se: (M,) the same for that C-step's reference controllers;
            None before there is one (nothing is rejected).
    """
    sample_cost = np.asarray(sample_cost, dtype=np.float64)
    if reference_cost is None:
        return np.zeros(sample_cost.shape, dtype=bool)
    reference_cost = np.asarray(reference_cost, dtype=np.float64)
    increase = sample_cost - reference_cost
    noise = np.hypot(np.asarray(sample_cost_se, dtype=np.float64), np.asarray(reference_cost_se, dtype=np.float64))
    return (increase > config.max_cost_increase * np.abs(reference_cost)) & (increase > config.rejection_z * noise)


def rejected_step_mult(step_mult: np.ndarray, config: StepSizeConfig) -> np.ndarray:
    """The multiplier after a rejected step: scaled by min_ratio, within the multiplier's bounds."""
    return np.clip(np.asarray(step_mult, float) * config.min_ratio, config.min_step_mult, config.max_step_mult)
