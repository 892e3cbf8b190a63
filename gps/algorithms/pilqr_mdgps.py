"""PILQR-MDGPS: MDGPS whose C-step is PILQR (the reference code's ``AlgorithmMDGPSPILQR``).

As in MDGPS the LQR step is constrained to the global policy linearised around the samples and the
S-step distils the new controllers into the policy; as in PILQR a PI² step on the residual of the
sampled cost corrects the LQR controllers (:mod:`gps.algorithms.pilqr`). The PI² correction
reweights the local controllers' own samples, so they are always what is sampled
(``sample_on_policy`` is refused).

PI²'s covariance update must not shrink the LQR's covariance here (``pi2.min_covariance_scale``
1 by default): the S-step copies the controllers' covariance into the policy, to which the next LQR
step is constrained, so a shrink on each C-step compounds from iteration to iteration. On
push_block_mdgps at 0.5 the controllers ended with a fifth of MDGPS's action variance and the policy,
trained on their narrower samples, failed more of the perturbed starts (README).

Which rule sets the LQR's step multiplier (``step_rule``):

* ``"policy"`` (the default): MDGPS's shared rule, from the predicted against the actual improvement
  of the linearised policy. A mirror-descent step must shrink as the policy converges, or the
  controllers keep their full KL distance from a policy the S-step cannot follow; this rule anneals
  it as the policy stops improving, and because the prediction is made on the fitted model, a step
  that the model got wrong shrinks it too. The PI² correction is part of the same step, so its bound
  on the weights is ``pi2.kl_bound`` times the multiplier where that is below 1: the combined step
  anneals as a whole. At a fixed PI² bound the LQR's step reaches its floor (1 nat over the horizon
  on push_block_mdgps) while PI² alone keeps the controllers 11–19 nats from the policy.
* ``"residual"``: PILQR's rule (the reference code's ``AlgorithmMDGPSPILQR``): the multiplier follows
  the residual's share of the cost alone. Where the model is right the step doubles up to
  ``max_step_mult`` however far the controllers already are from the policy; on push_block_mdgps the
  controllers end hundreds of nats from it and the policy falls behind them (README).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from gps.algorithms.global_policy import GlobalPolicyConfig
from gps.algorithms.local_controllers import LocalControllerConfig, LocalControllerState, LocalModels
from gps.algorithms.mdgps import MDGPS
from gps.algorithms.pi2 import pi2_metrics
from gps.algorithms.pilqr import ResidualStepConfig, residual_correction, residual_step_mult, sample_residuals, step_kl
from gps.checks import one_of, require
from gps.config import Config
from gps.policy_opt.linearization import PolicyLinearizationConfig
from gps.samples import SampleBatch
from gps.traj_opt.batch import ControllerBatch, DynamicsBatch
from gps.traj_opt.forward import forward_pass
from gps.traj_opt.path_integral import PathIntegralConfig

STEP_RULES = ("policy", "residual")


@dataclass(frozen=True)
class PILQRMDGPSConfig(Config):
    """Settings of PILQR-MDGPS.

    Args:
        local: the local controllers: dynamics prior, LQR, step-size bounds, initial controllers.
        policy: the global policy network and its S-step.
        policy_linearization: the GMM prior and regression that linearise the policy.
        pi2: the PI² correction on the residual (by default it never shrinks the LQR's covariance).
        step_rule: ``"policy"`` or ``"residual"`` (see the module docstring).
        pi2_follows_step: under the policy rule, scale PI²'s bound by the multiplier where it is
            below 1 (false: PI² keeps ``pi2.kl_bound`` whatever the LQR's step).
        step: how the LQR's step follows the residual under ``step_rule = "residual"``.
        sample_on_policy: must be false (kept so that MDGPS's sampling reads the same field).
    """

    local: LocalControllerConfig = field(default_factory=LocalControllerConfig)
    policy: GlobalPolicyConfig = field(default_factory=GlobalPolicyConfig)
    policy_linearization: PolicyLinearizationConfig = field(default_factory=PolicyLinearizationConfig)
    pi2: PathIntegralConfig = field(default_factory=lambda: PathIntegralConfig(min_covariance_scale=1.0))
    step_rule: str = "policy"
    pi2_follows_step: bool = True
    step: ResidualStepConfig = field(default_factory=ResidualStepConfig)
    sample_on_policy: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        one_of("PILQRMDGPSConfig.step_rule", self.step_rule, STEP_RULES)
        require(not self.sample_on_policy, "sample_on_policy must be false: PILQR's PI² step reweights the "
                "local controllers' own samples")


class PILQRMDGPS(MDGPS):
    """MDGPS with the PILQR C-step; state, S-step and checkpoints are MDGPS's."""

    name = "pilqr_mdgps"
    config_class = PILQRMDGPSConfig

    def cstep(self, local: LocalControllerState, models: LocalModels, linearizations, samples: list[SampleBatch]):
        """The step multipliers, LQR against the linearised policies, PI² on the residual."""
        config = self.config
        residuals, shares = sample_residuals(models, local.controllers, samples)
        step_mult = local.step_mult
        if local.last is not None:
            if config.step_rule == "policy":
                step_mult = self.shared_step_mult(local, linearizations, models.fit.dynamics, models.costs)
            else:
                step_mult = residual_step_mult(step_mult, shares, config.step, config.local.step_size)
        dynamics = models.fit.dynamics
        result = config.local.lqr.solve(dynamics, models.costs, linearizations, self.local.kl_targets(step_mult),
                                        local.eta)
        kl_bounds = None
        if config.step_rule == "policy" and config.pi2_follows_step:  # anneals with the LQR's (module docstring)
            kl_bounds = config.pi2.kl_bound * np.minimum(1.0, step_mult)
        controllers, pi2_results = residual_correction(result.controllers, samples, models.step_costs, residuals,
                                                       config.pi2, kl_bounds)
        batch = ControllerBatch.stack(controllers)
        # The S-step's KL diagnostics need the marginals of the controllers actually returned.
        result = dataclasses.replace(result, controllers=controllers,
                                     marginals=forward_pass(DynamicsBatch.stack(dynamics), batch))
        metrics = {"kl_total": step_kl(dynamics, controllers, linearizations).tolist(),
                   "residual_share": np.asarray(shares).tolist(), **pi2_metrics(pi2_results)}
        return step_mult, result, tuple(controllers), metrics
