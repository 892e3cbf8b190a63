"""Time-varying linear-Gaussian controllers and their initialisation."""

from gps.controllers.linear_gaussian import LinearGaussianController

__all__ = ["LinearGaussianController"]
