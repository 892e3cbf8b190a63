"""The global policy π_θ(u_t | o_t) = N(μ_θ(o_t), Σ_t): a torch network with a per-step covariance.

Observations come in two forms:

* a **state policy** ("mlp") sees the vector observation o, (dO,) — the state
  dimensions the agent selects for it (never the privileged target);
* a **visuomotor policy** sees a camera image (C, H, W) uint8 and the joint
  state (dS,) (joint angles and velocities).

In both cases the vector part is normalised inside the policy with
:class:`ObservationNormalization` (fitted from data at the first S-step).

The covariance is state-independent but time-varying, one Σ_t per step of the
horizon T: Σ_t = (mean over the rows at step t of P_nt)⁻¹, the S-step's closed
form per step. The local controllers' covariances vary with t (wide early,
narrow near the target); one matrix for all steps would leave a KL between
policy and controllers of several nats per step that no mean can remove. The
mean μ_θ stays stationary: t selects only the covariance.

Checkpoints are safetensors files (no pickle): the model's tensors, the
covariances (T, dU, dU), and JSON metadata with the network config and shapes.
Version 1 files hold one (dU, dU) covariance; they load with it repeated at
every step.
"""

from __future__ import annotations

import io
import json
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import torch
from safetensors import safe_open
from safetensors.torch import save as safetensors_save
from torch import nn

from gps.io import atomic_write_bytes
from gps.policy_opt.networks import NetworkConfig, build_network
from gps.policy_opt.normalization import Normalize, ObservationNormalization

CHECKPOINT_FORMAT = "gps.global_policy"
CHECKPOINT_VERSION = 2
# Version 1 stored one stationary (dU, dU) covariance and no horizon.
_READABLE_VERSIONS = (1, 2)
_MODEL_PREFIX = "model."
_COVARIANCE_KEY = "covariance"
# float64 copies of the normalisation (the model holds float32 buffers of the same values).
_NORMALIZATION_MEAN_KEY = "normalization.mean"
_NORMALIZATION_STD_KEY = "normalization.std"


@dataclass(frozen=True)
class PolicyInputs:
    """A batch of policy observations.

    Args:
        obs: the vector observation, (num, d) float: dO selected state dims for a
            state policy, the joint state dS for a visuomotor policy.
        images: (num, C, H, W) uint8 camera images for a visuomotor policy; None otherwise.
    """

    obs: np.ndarray
    images: np.ndarray | None = None

    def __post_init__(self) -> None:
        obs = np.asarray(self.obs)
        if obs.ndim != 2:
            raise ValueError(f"obs must be (num, d), got shape {obs.shape}")
        object.__setattr__(self, "obs", obs)
        if self.images is not None:
            images = np.asarray(self.images)
            if images.ndim != 4 or images.shape[0] != obs.shape[0]:
                raise ValueError(f"images must be (num, C, H, W) with num={obs.shape[0]}, got {images.shape}")
            if images.dtype != np.uint8:
                raise ValueError(f"images must be uint8, got {images.dtype}")
            object.__setattr__(self, "images", images)

    @classmethod
    def from_batched(cls, obs: np.ndarray, images: np.ndarray | None = None) -> "PolicyInputs":
        """Flatten per-rollout arrays obs (N, T, d) and images (N, T, C, H, W) to num = N·T rows."""
        obs = np.asarray(obs)
        flat_images = None if images is None else np.asarray(images).reshape(-1, *np.shape(images)[2:])
        return cls(obs.reshape(-1, obs.shape[-1]), flat_images)

    @property
    def num(self) -> int:
        return self.obs.shape[0]

    def select(self, rows: np.ndarray) -> "PolicyInputs":
        """The rows ``rows`` (an index or boolean array) of every field."""
        return PolicyInputs(self.obs[rows], None if self.images is None else self.images[rows])


def covariance_from_precisions(precisions: np.ndarray, time_steps: np.ndarray, horizon: int) -> np.ndarray:
    """Σ_t = (mean of P_n over the rows n at step t)⁻¹ for every t < horizon; returns (T, dU, dU) float64.

    Args:
        precisions: target precisions P_n, (num, dU, dU).
        time_steps: the step of each row, (num,) ints in [0, horizon).
        horizon: T.
    Raises:
        ValueError: if the shapes disagree, a step has no row, or a mean precision is not positive definite.
    """
    precisions = np.asarray(precisions, dtype=np.float64)
    time_steps = np.asarray(time_steps)
    if precisions.ndim != 3 or precisions.shape[1] != precisions.shape[2] or precisions.shape[0] == 0:
        raise ValueError(f"precisions must be (num ≥ 1, dU, dU), got {precisions.shape}")
    if time_steps.shape != precisions.shape[:1] or not np.issubdtype(time_steps.dtype, np.integer):
        raise ValueError(f"time_steps must be ({precisions.shape[0]},) ints, got {time_steps.dtype} {time_steps.shape}")
    if time_steps.min() < 0 or time_steps.max() >= horizon:
        raise ValueError(f"time_steps must lie in [0, {horizon}), got [{time_steps.min()}, {time_steps.max()}]")
    counts = np.bincount(time_steps, minlength=horizon)
    if not (counts > 0).all():
        raise ValueError(f"no target precision at steps {np.flatnonzero(counts == 0).tolist()}; cannot form Σ_t there")
    sums = np.zeros((horizon,) + precisions.shape[1:])
    np.add.at(sums, time_steps, precisions)
    mean_precision = sums / counts[:, None, None]
    mean_precision = 0.5 * (mean_precision + np.swapaxes(mean_precision, -1, -2))
    try:
        chol = np.linalg.cholesky(mean_precision)
    except np.linalg.LinAlgError:
        raise ValueError("a mean target precision is not positive definite; cannot form Σ_t") from None
    inv_chol = np.linalg.solve(chol, np.broadcast_to(np.eye(chol.shape[-1]), chol.shape))
    covariance = np.swapaxes(inv_chol, -1, -2) @ inv_chol
    return 0.5 * (covariance + np.swapaxes(covariance, -1, -2))


class StatePolicyModel(nn.Module):
    """Normalisation + network for a state policy: obs (B, dO) → μ (B, dU)."""

    def __init__(self, network: nn.Module, obs_dim: int) -> None:
        super().__init__()
        self.normalize = Normalize(obs_dim)
        self.network = network

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        # float64 observations (numpy's default) are taken too: an exported file is called by users.
        return self.network(self.normalize(obs.to(torch.float32)))


class VisuomotorPolicyModel(nn.Module):
    """Normalisation of the state + network: image (B, C, H, W) uint8, state (B, dS) → μ (B, dU)."""

    def __init__(self, network: nn.Module, state_dim: int) -> None:
        super().__init__()
        self.normalize = Normalize(state_dim)
        self.network = network

    def forward(self, image: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        return self.network(image, self.normalize(state.to(torch.float32)))


class GlobalPolicy:
    """π_θ(u_t | o_t) = N(μ_θ(o_t), Σ_t), rolled out through the agent's policy protocol.

    Args:
        config: the network.
        obs_dim: the vector observation size (dO for "mlp", dS for "visuomotor").
        action_dim: dU.
        horizon: T, the number of steps with their own covariance Σ_t.
        image_shape: (C, H, W) for "visuomotor"; None for "mlp".
        seed: seeds the weight initialisation (scoped: the global torch RNG is
            restored afterwards).

    Until the first S-step the normalisation is the identity and Σ_t = I.
    The model lives on the CPU between S-steps (the trainer moves it for
    training and back).
    """

    def __init__(
        self,
        config: NetworkConfig,
        obs_dim: int,
        action_dim: int,
        horizon: int,
        image_shape: tuple[int, int, int] | None = None,
        seed: int = 0,
    ) -> None:
        if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
            raise ValueError(f"horizon must be a positive int, got {horizon!r}")
        self.config = config
        self.obs_dim = int(obs_dim)
        self.action_dim = int(action_dim)
        self.horizon = int(horizon)
        self.image_shape = None if image_shape is None else tuple(int(d) for d in image_shape)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            network = build_network(config, self.obs_dim, self.action_dim, self.image_shape)
        self.model: nn.Module = (
            StatePolicyModel(network, self.obs_dim)
            if config.kind == "mlp"
            else VisuomotorPolicyModel(network, self.obs_dim)
        )
        self.model.eval()
        self._normalization = ObservationNormalization.identity(self.obs_dim)
        self.normalization_fitted = False
        self.set_covariance(np.broadcast_to(np.eye(self.action_dim), (self.horizon, self.action_dim, self.action_dim)))

    # ----------------------------------------------------------------- state

    @property
    def uses_images(self) -> bool:
        return self.config.kind == "visuomotor"

    @property
    def normalization(self) -> ObservationNormalization:
        """The vector observation's normalisation (arrays, float64)."""
        return self._normalization

    def set_normalization(self, normalization: ObservationNormalization) -> None:
        """Use ``normalization`` inside the policy from now on."""
        self.model.normalize.set(normalization)
        self._normalization = normalization
        self.normalization_fitted = True

    @property
    def covariance(self) -> np.ndarray:
        """Σ_t, (T, dU, dU) float64."""
        return self._covariance

    @property
    def covariance_chol(self) -> np.ndarray:
        """Lower Cholesky factors L_t of Σ_t, (T, dU, dU) float64."""
        return self._covariance_chol

    @property
    def precision(self) -> np.ndarray:
        """Σ_t⁻¹, (T, dU, dU) float64."""
        return self._precision

    def set_covariance(self, covariance: np.ndarray) -> None:
        """Set Σ_t (T, dU, dU), each symmetric positive definite; the factors and inverses follow."""
        covariance = np.asarray(covariance, dtype=np.float64)
        shape = (self.horizon, self.action_dim, self.action_dim)
        if covariance.shape != shape:
            raise ValueError(f"covariance must be {shape}, got {covariance.shape}")
        covariance = 0.5 * (covariance + np.swapaxes(covariance, -1, -2))
        try:
            chol = np.linalg.cholesky(covariance)
        except np.linalg.LinAlgError:
            raise ValueError("policy covariance is not positive definite") from None
        inv_chol = np.linalg.solve(chol, np.broadcast_to(np.eye(self.action_dim), shape))
        self._covariance = covariance
        self._covariance_chol = chol
        self._precision = np.swapaxes(inv_chol, -1, -2) @ inv_chol

    # ---------------------------------------------------------------- acting

    def _split_observation(self, observation: Any) -> tuple[np.ndarray | None, np.ndarray]:
        """(image (C, H, W) uint8 or None, vector (d,)) from an array, a mapping or a pair."""
        if observation is None:
            raise ValueError("a global policy acts on the observation; the agent passed observation=None")
        if isinstance(observation, Mapping):
            if self.uses_images:
                try:
                    return np.asarray(observation["image"]), np.asarray(observation["state"])
                except KeyError as missing:
                    raise ValueError(f"visuomotor observation needs keys 'image' and 'state'; {missing} is missing") from None
            if "obs" not in observation:
                raise ValueError(f"state-policy observation mapping needs key 'obs', got keys {sorted(observation)}")
            return None, np.asarray(observation["obs"])
        if isinstance(observation, tuple):
            if not self.uses_images or len(observation) != 2:
                raise ValueError("a (image, state) pair is only for a visuomotor policy")
            return np.asarray(observation[0]), np.asarray(observation[1])
        if self.uses_images:
            raise ValueError("a visuomotor policy needs {'image': (C, H, W) uint8, 'state': (dS,)}, got an array")
        return None, np.asarray(observation)

    def act(self, t: int, x: np.ndarray, noise: np.ndarray, observation: Any = None) -> np.ndarray:
        """u = μ_θ(o) + L_t noise, (dU,) float64; ``noise`` zero gives the mean (evaluation).

        Args:
            t: time step in [0, T): selects Σ_t (the mean μ_θ is stationary).
            x: state (dX,) (unused: the global policy never sees privileged state).
            noise: standard-normal noise (dU,).
            observation: for a state policy, the observation (dO,) (or ``{"obs": …}``);
                for a visuomotor policy, ``{"image": (C, H, W) uint8, "state": (dS,)}``
                or the pair ``(image, state)``.
        """
        if not 0 <= t < self.horizon:
            raise ValueError(f"time step {t} is outside the policy's horizon [0, {self.horizon})")
        image, vector = self._split_observation(observation)
        if vector.shape != (self.obs_dim,):
            raise ValueError(f"policy observation must be ({self.obs_dim},), got {vector.shape}")
        vector_t = torch.as_tensor(vector, dtype=torch.float32).reshape(1, -1)
        with torch.inference_mode():
            if self.uses_images:
                if image.shape != self.image_shape or image.dtype != np.uint8:
                    raise ValueError(f"policy image must be uint8 {self.image_shape}, got {image.dtype} {image.shape}")
                image_t = torch.from_numpy(np.ascontiguousarray(image)).unsqueeze(0)
                mean = self.model(image_t, vector_t)
            else:
                mean = self.model(vector_t)
        return mean[0].numpy().astype(np.float64) + self._covariance_chol[t] @ np.asarray(noise, dtype=np.float64)

    def check_inputs(self, inputs: PolicyInputs) -> None:
        """Raise ValueError unless ``inputs`` fit this policy's observation shapes."""
        if inputs.obs.shape[1] != self.obs_dim:
            raise ValueError(f"obs have dimension {inputs.obs.shape[1]}, the policy expects {self.obs_dim}")
        if self.uses_images:
            if inputs.images is None:
                raise ValueError("a visuomotor policy needs images")
            if tuple(inputs.images.shape[1:]) != self.image_shape:
                raise ValueError(f"images are {tuple(inputs.images.shape[1:])}, the policy expects {self.image_shape}")
        elif inputs.images is not None:
            raise ValueError("a state policy takes no images")

    def forward_tensors(self, obs: torch.Tensor, images: torch.Tensor | None) -> torch.Tensor:
        """μ_θ for tensors on the model's device: obs (B, d) float32, images (B, C, H, W) uint8 or None."""
        if self.uses_images:
            return self.model(images, obs)
        return self.model(obs)

    def mean_actions(self, inputs: PolicyInputs, batch_size: int = 1024) -> np.ndarray:
        """μ_θ(o) for every row of ``inputs``, (num, dU) float64 (e.g. to linearise the policy)."""
        self.check_inputs(inputs)
        device = next(self.model.parameters()).device
        means = np.empty((inputs.num, self.action_dim), dtype=np.float64)
        with torch.inference_mode():
            for start in range(0, inputs.num, batch_size):  # batches bound memory for images
                rows = slice(start, start + batch_size)
                obs = torch.as_tensor(inputs.obs[rows], dtype=torch.float32, device=device)
                images = None if inputs.images is None else torch.as_tensor(inputs.images[rows], device=device)
                means[rows] = self.forward_tensors(obs, images).cpu().numpy()
        return means

    # ----------------------------------------------------------- persistence

    def _metadata(self) -> dict[str, Any]:
        return {
            "format": CHECKPOINT_FORMAT,
            "version": CHECKPOINT_VERSION,
            "network_config": self.config.to_json(),
            "obs_dim": self.obs_dim,
            "action_dim": self.action_dim,
            "horizon": self.horizon,
            "image_shape": None if self.image_shape is None else list(self.image_shape),
            "normalization_fitted": self.normalization_fitted,
        }

    def save(self, path: str | Path) -> None:
        """Write weights, normalisation, Σ_t (T, dU, dU) and metadata to a safetensors file, atomically."""
        tensors = {
            _MODEL_PREFIX + name: tensor.detach().cpu().contiguous()
            for name, tensor in self.model.state_dict().items()
        }
        tensors[_COVARIANCE_KEY] = torch.from_numpy(self._covariance.copy())
        tensors[_NORMALIZATION_MEAN_KEY] = torch.from_numpy(self._normalization.mean.copy())
        tensors[_NORMALIZATION_STD_KEY] = torch.from_numpy(self._normalization.std.copy())
        data = safetensors_save(tensors, metadata={"gps": json.dumps(self._metadata(), sort_keys=True)})
        atomic_write_bytes(Path(path), data)

    @staticmethod
    def _read(path: str | Path) -> tuple[dict[str, Any], dict[str, torch.Tensor]]:
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"policy checkpoint {path} is missing")
        try:
            with safe_open(str(path), framework="pt") as handle:
                raw = (handle.metadata() or {}).get("gps")
                tensors = {key: handle.get_tensor(key) for key in handle.keys()}
        except Exception as error:  # safetensors raises its own error types for corrupt headers
            raise ValueError(f"policy checkpoint {path} is not a readable safetensors file ({error})") from None
        if raw is None:
            raise ValueError(f"policy checkpoint {path} has no 'gps' metadata")
        metadata = json.loads(raw)
        if metadata.get("format") != CHECKPOINT_FORMAT or metadata.get("version") not in _READABLE_VERSIONS:
            raise ValueError(
                f"policy checkpoint {path} is format {metadata.get('format')!r} v{metadata.get('version')}, "
                f"expected {CHECKPOINT_FORMAT!r} v{' or v'.join(map(str, _READABLE_VERSIONS))}"
            )
        return metadata, tensors

    def _assign(self, tensors: Mapping[str, torch.Tensor], metadata: Mapping[str, Any], source: Path) -> None:
        """Copy checked tensors into the model; ValueError names any missing, extra or misshapen one."""
        expected = {_MODEL_PREFIX + name: t for name, t in self.model.state_dict().items()}
        expected_keys = set(expected) | {_COVARIANCE_KEY, _NORMALIZATION_MEAN_KEY, _NORMALIZATION_STD_KEY}
        missing, extra = sorted(expected_keys - set(tensors)), sorted(set(tensors) - expected_keys)
        if missing or extra:
            raise ValueError(f"policy checkpoint {source} does not match the network: missing {missing}, unexpected {extra}")
        for key, target in expected.items():
            if tuple(tensors[key].shape) != tuple(target.shape):
                raise ValueError(
                    f"policy checkpoint {source}: {key} has shape {tuple(tensors[key].shape)}, "
                    f"the network expects {tuple(target.shape)}"
                )
        for key in (_NORMALIZATION_MEAN_KEY, _NORMALIZATION_STD_KEY):
            if tuple(tensors[key].shape) != (self.obs_dim,):
                raise ValueError(f"policy checkpoint {source}: {key} has shape {tuple(tensors[key].shape)}, expected ({self.obs_dim},)")
        self.set_covariance(self._stored_covariance(tensors[_COVARIANCE_KEY].numpy().astype(np.float64),
                                                    metadata["version"], source))
        state = {key[len(_MODEL_PREFIX):]: tensors[key] for key in expected}
        self.model.load_state_dict(state, strict=True)
        self.set_normalization(
            ObservationNormalization(
                tensors[_NORMALIZATION_MEAN_KEY].numpy().astype(np.float64),
                tensors[_NORMALIZATION_STD_KEY].numpy().astype(np.float64),
            )
        )
        self.normalization_fitted = bool(metadata.get("normalization_fitted", False))

    def _stored_covariance(self, covariance: np.ndarray, version: int, source: Path) -> np.ndarray:
        """Σ_t (T, dU, dU) from a file's covariance: version 2 stores (T, dU, dU), version 1 one (dU, dU),
        repeated at every step."""
        square = (self.action_dim, self.action_dim)
        expected = square if version == 1 else (self.horizon,) + square
        if covariance.shape != expected:
            raise ValueError(f"policy checkpoint {source}: covariance has shape {covariance.shape}, "
                             f"version {version} expects {expected}")
        return np.broadcast_to(covariance, (self.horizon,) + square)

    def load_state(self, path: str | Path) -> None:
        """Load a checkpoint into this policy; ValueError if its config or shapes differ.

        A version-1 file (one covariance, no horizon) loads with its Σ at every step of this policy's T.
        """
        metadata, tensors = self._read(path)
        mine = self._metadata()
        keys = ("network_config", "obs_dim", "action_dim", "image_shape") + (("horizon",) if "horizon" in metadata else ())
        for key in keys:
            if metadata.get(key) != mine[key]:
                raise ValueError(f"policy checkpoint {path} has {key}={metadata.get(key)!r}, this policy has {mine[key]!r}")
        self._assign(tensors, metadata, Path(path))

    @classmethod
    def load(cls, path: str | Path, horizon: int | None = None) -> "GlobalPolicy":
        """The policy saved at ``path``; ValueError if the file's tensors do not fit its own metadata.

        Args:
            horizon: T; a version-2 file names its own (a different ``horizon`` is an error), a
                version-1 file has none and needs it (its one covariance is repeated over the T steps).
        """
        metadata, tensors = cls._read(path)
        stored = metadata.get("horizon")
        if stored is None and horizon is None:
            raise ValueError(f"policy checkpoint {path} is version {metadata.get('version')} with one covariance "
                             f"and no horizon; pass horizon=T to load it")
        if stored is not None and horizon is not None and stored != horizon:
            raise ValueError(f"policy checkpoint {path} has horizon={stored}, not {horizon}")
        try:
            config = NetworkConfig.from_json(metadata["network_config"])
            image_shape = metadata["image_shape"]
            policy = cls(
                config,
                obs_dim=int(metadata["obs_dim"]),
                action_dim=int(metadata["action_dim"]),
                horizon=int(horizon if stored is None else stored),
                image_shape=None if image_shape is None else tuple(image_shape),
            )
        except (KeyError, TypeError) as error:
            raise ValueError(f"policy checkpoint {path} has malformed metadata ({error!r})") from None
        policy._assign(tensors, metadata, Path(path))
        return policy

    def export_torchscript(self, path: str | Path, metadata: Mapping[str, Any] | None = None) -> None:
        """Write μ_θ (normalisation included) as a TorchScript module that needs torch alone.

        The module's ``forward`` is ``(obs (B, dO)) → (B, dU)`` for a state policy and
        ``(image (B, C, H, W) uint8, state (B, dS)) → (B, dU)`` for a visuomotor one.
        The metadata and Σ_t (T, dU, dU) ride along as the extra file ``gps_policy.json``
        (``torch.jit.load(path, _extra_files={"gps_policy.json": ""})``), with ``metadata`` added.
        """
        self.model.cpu().eval()
        with warnings.catch_warnings():
            # Recent torch marks torch.jit.script deprecated; it still yields a torch-only artefact.
            warnings.simplefilter("ignore", DeprecationWarning)
            scripted = torch.jit.script(self.model)
            buffer = io.BytesIO()
            torch.jit.save(scripted, buffer, _extra_files={"gps_policy.json": self.export_metadata(metadata)})
        atomic_write_bytes(Path(path), buffer.getvalue())

    def export_metadata(self, metadata: Mapping[str, Any] | None = None) -> str:
        """What an exported file carries besides μ_θ, as JSON: the checkpoint metadata (network config,
        shapes, horizon), ``covariance``, Σ_t as nested lists (T, dU, dU), and ``metadata`` (what the
        run knows of the observation and the action: :func:`gps.evaluation.run_export_metadata`)."""
        return json.dumps({**self._metadata(), "covariance": self._covariance.tolist(), **(metadata or {})})
