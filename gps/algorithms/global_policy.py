"""What GPS algorithms share about the global policy: its config, observations, S-step data."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gps.controllers.linear_gaussian import LinearGaussianController
from gps.policy_opt.networks import NetworkConfig
from gps.policy_opt.policy import GlobalPolicy, PolicyInputs
from gps.policy_opt.trainer import SStepConfig
from gps.samples import SampleBatch, StateLayout
from gps.task import Task

FULL_STATE = ("joint_pos", "joint_vel", "ee_points", "ee_point_vel")


@dataclass(frozen=True)
class GlobalPolicyConfig:
    """The global policy π_θ(u | o) and its S-step.

    Args:
        network: "mlp" on a state vector, or "visuomotor" on camera images plus a state vector.
        observed_state: the state slices the policy sees, in order (for a vision policy the
            joint angles and velocities only: it must find the target in the image).
        sstep: optimiser settings of each S-step.
        seed: seeds the weight initialisation.
    """

    network: NetworkConfig = field(default_factory=NetworkConfig)
    observed_state: tuple[str, ...] = FULL_STATE
    sstep: SStepConfig = field(default_factory=SStepConfig)
    seed: int = 0

    def __post_init__(self) -> None:
        if not self.observed_state:
            raise ValueError("observed_state must name at least one state slice")
        if len(set(self.observed_state)) != len(self.observed_state):
            raise ValueError(f"observed_state names a slice twice: {self.observed_state}")


def observed_indices(layout: StateLayout, names: tuple[str, ...]) -> np.ndarray:
    """Indices into x of the observed slices, in order."""
    try:
        return np.concatenate([np.arange(layout.dim)[layout[name]] for name in names])
    except KeyError as error:
        raise ValueError(f"observed_state: {error.args[0]}") from None


def build_global_policy(config: GlobalPolicyConfig, task: Task) -> GlobalPolicy:
    """A fresh policy sized for ``task``; a vision policy needs the task's camera."""
    indices = observed_indices(task.agent.layout, config.observed_state)
    image_shape = None
    if config.network.kind == "visuomotor":
        image_shape = getattr(task, "image_shape", None)
        if image_shape is None:
            raise ValueError("a visuomotor policy needs a task with a camera (set task.agent.camera)")
    return GlobalPolicy(config.network, obs_dim=len(indices), action_dim=task.agent.dU, image_shape=image_shape,
                        seed=config.seed)


class ObservingPolicy:
    """Rolls out a global policy through the agent protocol: it sees x only through ``indices``
    and, for a vision policy, the camera image the agent passes as ``observation["image"]``."""

    def __init__(self, policy: GlobalPolicy, indices: np.ndarray) -> None:
        self.policy = policy
        self.indices = indices

    def act(self, t: int, x: np.ndarray, noise: np.ndarray, observation=None) -> np.ndarray:
        vector = x[self.indices]
        if self.policy.uses_images:
            if observation is None or "image" not in observation:
                raise ValueError("a vision policy needs camera images; the task's agent renders none")
            return self.policy.act(t, x, noise, observation={"image": observation["image"], "state": vector})
        return self.policy.act(t, x, noise, observation=vector)


def policy_inputs(samples: list[SampleBatch], indices: np.ndarray, uses_images: bool) -> PolicyInputs:
    """All (n, t) observations of all conditions, flattened in condition, sample, step order."""
    obs = np.concatenate([batch.X[..., indices].reshape(-1, len(indices)) for batch in samples])
    images = None
    if uses_images:
        if any(batch.images is None for batch in samples):
            raise ValueError("a vision policy needs samples with images (set task.agent.camera)")
        images = np.concatenate([batch.images.reshape((-1,) + batch.images.shape[2:]) for batch in samples])
    return PolicyInputs(obs=obs, images=images)


def controller_targets(samples: list[SampleBatch], controllers: tuple[LinearGaussianController, ...]):
    """The S-step targets: each local controller's mean action and precision at its samples' states.

    Returns:
        mean (num, dU) and precision (num, dU, dU), rows in the order of :func:`policy_inputs`.
    """
    means, precisions = [], []
    for batch, controller in zip(samples, controllers):
        mean = np.einsum("tux,ntx->ntu", controller.K, batch.X) + controller.k[None]
        means.append(mean.reshape(-1, controller.dU))
        precisions.append(np.broadcast_to(controller.inv_cov[None], (batch.N,) + controller.inv_cov.shape)
                          .reshape(-1, controller.dU, controller.dU))
    return np.concatenate(means), np.concatenate(precisions)
