"""Trajectory optimisation: KL-constrained LQR (the C-step), its forward pass, KL and step size."""

from gps.traj_opt.batch import ControllerBatch, CostBatch, DynamicsBatch
from gps.traj_opt.dual import KLConstrainedLQR, TrajOptResult
from gps.traj_opt.errors import TrajOptError
from gps.traj_opt.forward import Marginals, expected_cost, forward_pass
from gps.traj_opt.kl import trajectory_kl
from gps.traj_opt.lqr import BackwardPassResult, kl_backward_pass, lqr_backward
from gps.traj_opt.step_size import StepSizeConfig, adapt_step_mult, kl_target

__all__ = ["BackwardPassResult", "ControllerBatch", "CostBatch", "DynamicsBatch", "KLConstrainedLQR", "Marginals",
           "StepSizeConfig", "TrajOptError", "TrajOptResult", "adapt_step_mult", "expected_cost", "forward_pass",
           "kl_backward_pass", "kl_target", "lqr_backward", "trajectory_kl"]
