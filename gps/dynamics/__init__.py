"""Time-varying linear-Gaussian dynamics, fitted with a GMM-based NIW prior."""

from gps.dynamics.fit import fit_dynamics
from gps.dynamics.gmm import GaussianMixtureModel
from gps.dynamics.linear_gaussian import LinearGaussianDynamics
from gps.dynamics.niw import (LinearGaussianConditional, NormalInverseWishart, condition_on_inputs,
                              fit_linear_gaussian, map_joint_gaussian)
from gps.dynamics.prior import DynamicsPrior, DynamicsPriorConfig

__all__ = ["DynamicsPrior", "DynamicsPriorConfig", "GaussianMixtureModel", "LinearGaussianConditional",
           "LinearGaussianDynamics", "NormalInverseWishart", "condition_on_inputs", "fit_dynamics",
           "fit_linear_gaussian", "map_joint_gaussian"]
