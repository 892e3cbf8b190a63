"""Policy optimisation (the S-step): global-policy networks, the policy and its trainer."""

from gps.policy_opt.networks import (
    ConvBackbone,
    MLP,
    MLPPolicyNetwork,
    NetworkConfig,
    VisuomotorNetwork,
    build_network,
)
from gps.policy_opt.normalization import Normalize, ObservationNormalization
from gps.policy_opt.policy import GlobalPolicy, PolicyInputs, covariance_from_precisions
from gps.policy_opt.spatial_softmax import SpatialSoftmax
from gps.policy_opt.trainer import PolicyTrainer, SStepConfig, SStepConvergence, SStepResult, resolve_device

__all__ = [
    "ConvBackbone",
    "GlobalPolicy",
    "MLP",
    "MLPPolicyNetwork",
    "NetworkConfig",
    "Normalize",
    "ObservationNormalization",
    "PolicyInputs",
    "PolicyTrainer",
    "SStepConfig",
    "SStepConvergence",
    "SStepResult",
    "SpatialSoftmax",
    "VisuomotorNetwork",
    "build_network",
    "covariance_from_precisions",
    "resolve_device",
]
