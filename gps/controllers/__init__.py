"""Time-varying linear-Gaussian controllers (the first ones of a task: gps.algorithms.initial)."""

from gps.controllers.linear_gaussian import LinearGaussianController

__all__ = ["LinearGaussianController"]
