"""Costs: value and full quadratic expansion, batched over samples and time."""

from gps.costs.action import ActionCost, ActionCostConfig
from gps.costs.base import Cost, CostExpansion, QuadraticCost, cost_value
from gps.costs.bounds import StateBoundsCost, StateBoundsCostConfig
from gps.costs.end_effector import EndEffectorCost, EndEffectorCostConfig
from gps.costs.penalty import PENALTIES, penalty_expansion, penalty_value
from gps.costs.ramps import RAMP_MODES, ramp_weights
from gps.costs.state import StateCost, StateCostConfig
from gps.costs.sum import WeightedSumCost

__all__ = [
    "ActionCost", "ActionCostConfig", "Cost", "CostExpansion", "EndEffectorCost", "EndEffectorCostConfig",
    "PENALTIES", "QuadraticCost", "RAMP_MODES", "StateBoundsCost", "StateBoundsCostConfig", "StateCost", "StateCostConfig", "WeightedSumCost",
    "cost_value", "penalty_expansion", "penalty_value", "ramp_weights",
]
