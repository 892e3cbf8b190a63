"""What GPS algorithms share about the global policy: its config, observations, S-step data."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Sequence

import numpy as np

from gps.algorithms.checkpoint import read_state, write_state
from gps.algorithms.local_algorithm import LocalControllerAlgorithm
from gps.checks import distinct, non_negative, require
from gps.config import Config
from gps.controllers.linear_gaussian import LinearGaussianController
from gps.dynamics.mixture_prior import NormalisedMixture
from gps.errors import UserError
from gps.policy_opt.linearization import PolicyLinearizationConfig, fit_policy_prior, linearize_policy
from gps.policy_opt.networks import NetworkConfig
from gps.policy_opt.policy import GlobalPolicy, PolicyInputs
from gps.policy_opt.trainer import PolicyTrainer, PredictionData, SStepConfig
from gps.samples import SampleBatch, StateLayout
from gps.task import DrawsScenes, Task

POLICY_FILE = "policy.safetensors"


@dataclass(frozen=True)
class GlobalPolicyConfig(Config):
    """The global policy π_θ(u | o) and its S-step.

    Args:
        network: "mlp" on a state vector, or "visuomotor" on camera images plus a state vector.
        observed_state: the state slices the policy sees, in order (for a vision policy the
            joint angles and velocities only: it must find the target in the image); None: the
            task's whole state, in its layout's order.
        sstep: optimiser settings of each S-step.
        seed: seeds the weight initialisation.
        predicted_state: visuomotor only: state slices the policy does not observe but estimates
            from its image and observed state, and acts on (``NetworkConfig.predicted_dim``; the
            S-step regresses the estimate onto their true values). Empty: none.
        scenes: with ``predicted_state``, how many extra scenes to draw once per run for that
            regression — the task's objects placed at random (the task must implement
            :class:`gps.task.DrawsScenes`); 0: the S-step's rows alone. No rollouts: images and
            states only, the simulated counterpart of labelled pose images.
    """

    network: NetworkConfig = field(default_factory=NetworkConfig)
    observed_state: tuple[str, ...] | None = None
    sstep: SStepConfig = field(default_factory=SStepConfig)
    seed: int = 0
    predicted_state: tuple[str, ...] = ()
    scenes: int = 0

    def __post_init__(self) -> None:
        super().__post_init__()
        require(not self.predicted_state or self.network.kind == "visuomotor",
                "predicted_state is for visuomotor policies (a state policy observes its state)")
        distinct("GlobalPolicyConfig.predicted_state", self.predicted_state)
        require(self.observed_state is None or not set(self.predicted_state) & set(self.observed_state),
                f"predicted_state {self.predicted_state} overlaps observed_state {self.observed_state}")
        non_negative("GlobalPolicyConfig.scenes", self.scenes)
        require(not self.scenes or self.predicted_state,
                "scenes train the estimate of predicted_state; name predicted_state too")
        if self.observed_state is not None:
            require(len(self.observed_state) > 0,
                    "observed_state must name at least one state slice (or be None: the whole state)")
            distinct("GlobalPolicyConfig.observed_state", self.observed_state)


def observed_indices(layout: StateLayout, names: tuple[str, ...] | None) -> np.ndarray:
    """Indices into x of the observed slices, in order; None: all of x."""
    if names is None:
        return np.arange(layout.dim)
    try:
        return np.concatenate([np.arange(layout.dim)[layout[name]] for name in names])
    except KeyError as error:
        raise ValueError(f"observed_state: {error.args[0]}") from None


def build_global_policy(config: GlobalPolicyConfig, task: Task) -> GlobalPolicy:
    """A fresh policy sized for ``task``; a vision policy needs the task's camera."""
    indices = observed_indices(task.agent.layout, config.observed_state)
    image_shape = None
    if config.network.kind == "visuomotor":
        image_shape = task.image_shape
        if image_shape is None:
            raise ValueError("a visuomotor policy needs a task with a camera (set task.agent.camera)")
    network = config.network
    if config.predicted_state:
        predicted = len(observed_indices(task.agent.layout, config.predicted_state))
        if network.predicted_dim not in (0, predicted):
            raise ValueError(f"network.predicted_dim is {network.predicted_dim}, but predicted_state "
                             f"{config.predicted_state} has {predicted} dimensions; leave predicted_dim unset")
        network = replace(network, predicted_dim=predicted)
    return GlobalPolicy(network, obs_dim=len(indices), action_dim=task.agent.dU, horizon=task.agent.T,
                        image_shape=image_shape, seed=config.seed)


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


def row_time_steps(samples: Sequence[SampleBatch]) -> np.ndarray:
    """The step t of every (n, t) row, (num,) ints, rows in the order of :func:`policy_inputs`."""
    return np.concatenate([np.tile(np.arange(batch.T), batch.N) for batch in samples])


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


def linearize_global_policy(policy: GlobalPolicy, inputs: PolicyInputs, samples: Sequence[SampleBatch],
                            previous: NormalisedMixture | None, seed: int | None,
                            config: PolicyLinearizationConfig, policy_mean: np.ndarray | None = None):
    """π̄_i per condition around its samples; the mixture prior is refitted unless ``seed`` is None.

    Args:
        policy_mean: μ_θ(o) at the samples, (num, dU), if already computed.
    Returns:
        (prior, linearizations): the mixture over [x; μ_θ] and M controllers K̄ (T, dU, dX).
    """
    flat_mean = policy.mean_actions(inputs) if policy_mean is None else policy_mean
    means, start = [], 0
    for batch in samples:
        means.append(flat_mean[start:start + batch.N * batch.T].reshape(batch.N, batch.T, -1))
        start += batch.N * batch.T
    X = [batch.X for batch in samples]
    prior = previous if seed is None else fit_policy_prior(X, means, seed, previous, config)
    linearizations = tuple(linearize_policy(x, mu, policy.covariance, prior, config) for x, mu in zip(X, means))
    return prior, linearizations


def stream_seed(seed: int, iteration: int, stream: int) -> int:
    """A 32-bit seed for one random stream of one iteration (resuming needs no RNG state)."""
    return int(np.random.SeedSequence([seed, iteration, stream]).generate_state(1)[0])


def load_policy_into(policy: GlobalPolicy, path: Path) -> GlobalPolicy:
    """Load saved weights into a policy of the expected shape; a mismatch or corrupt file is a UserError."""
    if not path.is_file():
        raise UserError(f"policy file {path} is missing")
    try:
        policy.load_state(path)
    except (ValueError, OSError, RuntimeError) as error:
        raise UserError(f"policy file {path} does not fit this task's policy or is corrupt ({error})") from None
    return policy


class GlobalPolicyAlgorithm(LocalControllerAlgorithm):
    """The second algorithm base, what MDGPS, BADMM and PILQR-MDGPS share: the local-controller
    layer (:class:`~gps.algorithms.local_algorithm.LocalControllerAlgorithm`), a global policy,
    their checkpoints.

    Subclasses set ``name`` and ``config_class`` and implement ``initial_state`` and ``iterate``; their
    configs carry ``local``, ``policy`` and ``sample_on_policy``, their states the fields ``local``
    (a :class:`~gps.algorithms.local_controllers.LocalControllerState`), ``policy`` and ``policy_prior``.
    """

    name = "global_policy"
    phases = "dynamics, C-step, S-step"
    trains_global_policy = True

    def __init__(self, config, task: Task) -> None:
        super().__init__(config, task)
        try:
            self.observed = observed_indices(task.agent.layout, config.policy.observed_state)
        except ValueError as error:
            raise UserError(f"algorithm.policy.{error}") from None
        self.predicted = None
        if config.policy.predicted_state:
            try:
                self.predicted = observed_indices(task.agent.layout, config.policy.predicted_state)
            except ValueError as error:
                raise UserError(f"algorithm.policy.predicted_{str(error).removeprefix('observed_')}") from None
        if config.policy.scenes and not isinstance(task, DrawsScenes):
            raise UserError(f"algorithm.policy.scenes = {config.policy.scenes}, but the task "
                            f"({type(task).__name__}) cannot draw scenes")
        self._scenes: tuple[PolicyInputs, np.ndarray] | None = None

    def prediction_data(self, samples: list[SampleBatch], seed: int) -> PredictionData | None:
        """The predictor's targets for an S-step on ``samples`` (rows in :func:`policy_inputs` order);
        None for a policy without a predictor. The scenes are drawn at the first call, from ``seed``
        (the run's seed), and kept: a resumed run draws the same ones."""
        if self.predicted is None:
            return None
        rows = np.concatenate([batch.X[..., self.predicted].reshape(-1, len(self.predicted)) for batch in samples])
        count = self.config.policy.scenes
        if not count:
            return PredictionData(rows)
        if self._scenes is None:
            states, images = self.task.random_scenes(count, stream_seed(seed, 0, 3))
            self._scenes = (PolicyInputs(obs=states[:, self.observed], images=images), states[:, self.predicted])
        return PredictionData(rows, *self._scenes)

    def policy_rows(self, policy: GlobalPolicy, samples: list[SampleBatch]) -> PolicyInputs:
        """What the policy sees at every sampled (n, t): the rows of every S-step and linearisation."""
        return policy_inputs(samples, self.observed, policy.uses_images)

    def sstep(self, trainer: PolicyTrainer, policy: GlobalPolicy, inputs: PolicyInputs, samples: list[SampleBatch],
              controllers, iteration: int, stream: int, seed: int):
        """Fit π_θ to the controllers' actions at the sampled states, weighted by their precisions."""
        mean, precision = controller_targets(samples, controllers)
        return trainer.train(policy, inputs, mean, precision, row_time_steps(samples),
                             iteration=2 * iteration + stream, prediction=self.prediction_data(samples, seed))

    def linearize(self, policy: GlobalPolicy, inputs: PolicyInputs, samples: list[SampleBatch],
                  previous: NormalisedMixture | None, seed: int | None, policy_mean: np.ndarray | None = None):
        """Refit the policy prior (unless ``seed`` is None: reuse ``previous``) and linearise per condition
        (``policy_mean``: μ_θ at the rows if known, e.g. from the S-step)."""
        return linearize_global_policy(policy, inputs, samples, previous, seed, self.config.policy_linearization,
                                       policy_mean)

    def new_policy(self) -> GlobalPolicy:
        try:
            return build_global_policy(self.config.policy, self.task)
        except ValueError as error:
            raise UserError(str(error)) from None

    def global_policy(self, state) -> ObservingPolicy | None:
        """The trained global policy as the agent rolls it out; None before the first S-step."""
        return ObservingPolicy(state.policy, self.observed) if state.policy.normalization_fitted else None

    def load_policy(self, folder: Path) -> ObservingPolicy:
        """The global policy saved in the checkpoint ``folder``, as the agent rolls it out (its network:
        ``.policy``); a missing, corrupt or misfitting file is a ``UserError``."""
        path = Path(folder) / POLICY_FILE
        if not path.is_file():
            raise UserError(f"checkpoint {folder} has no trained policy ({path.name} is missing)")
        return ObservingPolicy(load_policy_into(self.new_policy(), path), self.observed)

    def sampling_policies(self, state):
        policy = self.global_policy(state)
        if self.config.sample_on_policy and policy is not None:
            return [policy] * self.n_conditions
        return list(state.local.controllers)

    def sampled_controllers(self, state) -> list[LinearGaussianController] | None:
        """The local controllers this iteration's samples came from, or None when they came from the
        global policy (then the fitted models are not checked against them)."""
        sampled = self.sampling_policies(state)
        return sampled if all(isinstance(p, LinearGaussianController) for p in sampled) else None

    def save_common(self, state, folder: Path, arrays: dict[str, np.ndarray], meta: dict) -> None:
        """Write the local controllers, the policy prior, ``arrays``/``meta`` (the subclass's own)
        and the policy."""
        local_arrays, local_meta = self.local.to_arrays(state.local)
        arrays = {**local_arrays, **arrays}
        if state.policy_prior is not None:
            arrays.update(state.policy_prior.to_arrays("policy_prior/"))
        write_state(folder, self.name, arrays,
                    {"local": local_meta, "has_policy_prior": state.policy_prior is not None, **meta})
        state.policy.save(folder / POLICY_FILE)

    def load_common(self, folder: Path) -> tuple[dict[str, np.ndarray], dict, dict]:
        """Read a checkpoint: (arrays, meta, the shared state fields as keyword arguments)."""
        arrays, meta = read_state(folder, self.name)
        policy_prior = None
        if meta.get("has_policy_prior"):
            try:
                policy_prior = NormalisedMixture.from_arrays(arrays, "policy_prior/")
            except (KeyError, ValueError) as error:
                raise UserError(f"checkpoint policy prior is malformed ({error})") from None
        fields = {"local": self.local.from_arrays(arrays, meta.get("local")),
                  "policy": load_policy_into(self.new_policy(), folder / POLICY_FILE), "policy_prior": policy_prior}
        return arrays, meta, fields
