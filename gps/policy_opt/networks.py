"""Policy networks μ_θ(o): a state MLP and a visuomotor CNN with spatial softmax.

Each piece is a small ``nn.Module`` that knows its ``output_shape()``, so a
vision policy is *conv backbone + spatial softmax + MLP head*, each replaceable,
with every size computed from the one before. Networks are float32.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any, Literal, Mapping

import torch
from torch import nn

from gps.checks import non_negative, not_empty, positive, require
from gps.config import Config
from gps.policy_opt.spatial_softmax import SpatialSoftmax

NETWORK_KINDS = ("mlp", "visuomotor")


@dataclass(frozen=True)
class NetworkConfig(Config):
    """Which network μ_θ is and how big.

    Args:
        kind: "mlp" (observation vector → action) or "visuomotor"
            (image + joint state → action).
        hidden: widths of the fully connected ReLU layers (the whole MLP, or the
            visuomotor head).
        conv_channels: output channels of each convolution (visuomotor only).
        kernel_size: square kernel of every convolution, padded to keep size
            (visuomotor only).
        first_stride: stride of the first convolution; the rest use 1.
        num_kp: keypoints of the spatial softmax; None uses the last conv's channels.
        temperature: initial spatial-softmax temperature τ.
        learnable_temperature: learn τ with the weights.
        predicted_dim: visuomotor only: when > 0, a predictor MLP (widths ``hidden``) maps the
            feature points and the state to this many values — a part of the state the policy does
            not observe, such as an object's position relative to the hand, in normalised units —
            and the head acts on [predicted, state] alone (:class:`VisuomotorNetwork`). Set by
            ``GlobalPolicyConfig.predicted_state``, which names those slices.
    """

    kind: Literal["mlp", "visuomotor"] = "mlp"
    hidden: tuple[int, ...] = (64, 64)
    conv_channels: tuple[int, ...] = (32, 32, 32)
    kernel_size: int = 3
    first_stride: int = 2
    num_kp: int | None = None
    temperature: float = 1.0
    learnable_temperature: bool = True
    predicted_dim: int = 0

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("hidden", "conv_channels"):
            require(all(size > 0 for size in getattr(self, name)),
                    f"NetworkConfig.{name} sizes must be positive, got {getattr(self, name)!r}")
        not_empty("NetworkConfig.conv_channels", self.conv_channels)
        for name in ("kernel_size", "first_stride", "num_kp", "temperature"):
            positive(f"NetworkConfig.{name}", getattr(self, name))
        non_negative("NetworkConfig.predicted_dim", self.predicted_dim)
        require(not self.predicted_dim or self.kind == "visuomotor",
                "NetworkConfig.predicted_dim is for 'visuomotor' networks (a state policy sees its state)")

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict (tuples become lists)."""
        data = asdict(self)
        data["hidden"] = list(self.hidden)
        data["conv_channels"] = list(self.conv_channels)
        if not self.predicted_dim:
            del data["predicted_dim"]  # as before it existed: checkpoints of such networks are unchanged
        return data

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> "NetworkConfig":
        """Inverse of :meth:`to_json`; an unknown key is an error that names it."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"NetworkConfig has no field(s) {unknown}; known fields are {sorted(known)}")
        values = dict(data)
        for name in ("hidden", "conv_channels"):
            if name in values and isinstance(values[name], list):
                values[name] = tuple(values[name])
        return cls(**values)


class MLP(nn.Module):
    """Fully connected ReLU layers and a linear output: (B, input_dim) → (B, output_dim)."""

    def __init__(self, input_dim: int, output_dim: int, hidden: tuple[int, ...] = (64, 64)) -> None:
        super().__init__()
        if input_dim <= 0 or output_dim <= 0:
            raise ValueError(f"MLP dims must be positive, got input_dim={input_dim}, output_dim={output_dim}")
        layers: list[nn.Module] = []
        width = int(input_dim)
        for size in hidden:
            layers += [nn.Linear(width, int(size)), nn.ReLU()]
            width = int(size)
        layers.append(nn.Linear(width, int(output_dim)))
        self.layers = nn.Sequential(*layers)
        self.input_dim = int(input_dim)
        self.output_dim = int(output_dim)

    def output_shape(self) -> tuple[int]:
        """(output_dim,)."""
        return (self.output_dim,)

    def forward(self, inputs: torch.Tensor) -> torch.Tensor:
        """(B, input_dim) → (B, output_dim)."""
        return self.layers(inputs)


class MLPPolicyNetwork(nn.Module):
    """μ_θ(o) for a state policy: observation (B, obs_dim) → action mean (B, action_dim)."""

    def __init__(self, obs_dim: int, action_dim: int, hidden: tuple[int, ...] = (64, 64)) -> None:
        super().__init__()
        self.obs_dim = int(obs_dim)
        self.action_dim = int(action_dim)
        self.mlp = MLP(self.obs_dim, self.action_dim, hidden)

    def output_shape(self) -> tuple[int]:
        """(action_dim,)."""
        return self.mlp.output_shape()

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """(B, obs_dim) float32 → (B, action_dim)."""
        return self.mlp(obs)


class ConvBackbone(nn.Module):
    """Convolutions with ReLU, the first strided: (B, C, H, W) → (B, C_last, H', W').

    Every convolution has a square ``kernel_size`` kernel and padding
    ``kernel_size // 2``, so only the strided first layer shrinks the map.
    """

    def __init__(
        self,
        input_shape: tuple[int, int, int],
        channels: tuple[int, ...] = (32, 32, 32),
        kernel_size: int = 3,
        first_stride: int = 2,
    ) -> None:
        super().__init__()
        if len(input_shape) != 3 or any(int(d) <= 0 for d in input_shape):
            raise ValueError(f"input_shape must be (C, H, W) with positive sizes, got {input_shape}")
        if len(channels) == 0:
            raise ValueError("ConvBackbone needs at least one convolution")
        self.input_shape = tuple(int(d) for d in input_shape)
        in_channels, height, width = self.input_shape
        padding = kernel_size // 2
        layers: list[nn.Module] = []
        for index, out_channels in enumerate(channels):
            stride = first_stride if index == 0 else 1
            layers += [nn.Conv2d(in_channels, int(out_channels), kernel_size, stride=stride, padding=padding), nn.ReLU()]
            height = (height + 2 * padding - kernel_size) // stride + 1
            width = (width + 2 * padding - kernel_size) // stride + 1
            in_channels = int(out_channels)
        if height <= 0 or width <= 0:
            raise ValueError(f"image {self.input_shape} is too small for these convolutions")
        self.layers = nn.Sequential(*layers)
        self._output_shape = (in_channels, height, width)

    def output_shape(self) -> tuple[int, int, int]:
        """(C_last, H', W')."""
        return self._output_shape

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """(B, C, H, W) float → (B, C_last, H', W')."""
        return self.layers(images)


class VisuomotorNetwork(nn.Module):
    """μ_θ(image, state): conv backbone → spatial softmax → [feature points, state] → MLP head.

    With ``predicted_dim`` > 0 the feature points and the state first go through a predictor — an
    MLP plus a linear map of the state alone — to ŝ (B, predicted_dim), an estimate of state the
    policy does not observe (trained with its own
    regression loss in the S-step, see :mod:`gps.policy_opt.trainer`), and the head acts on
    [ŝ, state], with ŝ's gradient stopped there: a bottleneck that makes the policy act on what a
    state policy would see instead of on whatever in the image told the training conditions apart.
    The linear path makes an estimate that is the observed state minus what the image shows (a tool
    point relative to a hole: its world position, observed, minus the hole's) exact to represent;
    through the MLP alone such a difference of two large quantities is learnt only coarsely. ŝ is in
    normalised units: the buffers ``predicted_mean``/``predicted_std`` (predicted_dim,) map it to
    the state's units.

    Args:
        image_shape: (C, H, W) of the camera images.
        state_dim: size of the joint state fed beside the image (angles and velocities).
        action_dim: dU (torques).
        conv_channels, kernel_size, first_stride: the backbone, see :class:`ConvBackbone`.
        num_kp, temperature, learnable_temperature: the :class:`SpatialSoftmax`.
        hidden: the fully connected ReLU layers of the head (and of the predictor).
        predicted_dim: size of ŝ; 0 for none.

    Shape:
        image (B, C, H, W) uint8 (scaled to [0, 1] here; a float image is taken
        as already in [0, 1]), state (B, state_dim) float32 → (B, action_dim).
    """

    def __init__(
        self,
        image_shape: tuple[int, int, int],
        state_dim: int,
        action_dim: int,
        conv_channels: tuple[int, ...] = (32, 32, 32),
        first_stride: int = 2,
        num_kp: int | None = None,
        temperature: float = 1.0,
        learnable_temperature: bool = True,
        hidden: tuple[int, ...] = (64, 64),
        kernel_size: int = 3,
        predicted_dim: int = 0,
    ) -> None:
        super().__init__()
        if state_dim < 0:
            raise ValueError(f"state_dim must be non-negative, got {state_dim}")
        self.image_shape = tuple(int(d) for d in image_shape)
        self.state_dim = int(state_dim)
        self.action_dim = int(action_dim)
        self.backbone = ConvBackbone(self.image_shape, conv_channels, kernel_size, first_stride)
        self.spatial_softmax = SpatialSoftmax(
            self.backbone.output_shape(), num_kp, temperature, learnable_temperature
        )
        num_points, coords = self.spatial_softmax.output_shape()
        self.feature_dim = num_points * coords
        self.predicted_dim = int(predicted_dim)
        if self.predicted_dim:
            self.predictor = MLP(self.feature_dim + self.state_dim, self.predicted_dim, hidden)
            self.register_buffer("predicted_mean", torch.zeros(self.predicted_dim))
            self.register_buffer("predicted_std", torch.ones(self.predicted_dim))
            self.head = MLP(self.predicted_dim + self.state_dim, self.action_dim, hidden)
            self.predictor_linear = nn.Linear(self.state_dim, self.predicted_dim)
        else:
            self.predictor = nn.Identity()  # unused; keeps forward scriptable
            self.predictor_linear = nn.Identity()
            self.head = MLP(self.feature_dim + self.state_dim, self.action_dim, hidden)

    def output_shape(self) -> tuple[int]:
        """(action_dim,)."""
        return self.head.output_shape()

    def feature_points(self, image: torch.Tensor) -> torch.Tensor:
        """Expected keypoint coordinates (B, K, 2) as (x, y) in [−1, 1]."""
        if image.dtype == torch.uint8:
            pixels = image.to(torch.float32) / 255.0
        else:
            pixels = image.to(torch.float32)
        return self.spatial_softmax(self.backbone(pixels))

    def predict(self, image: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """ŝ, normalised: (B, C, H, W) uint8 and (B, state_dim) → (B, predicted_dim)."""
        points = self.feature_points(image).flatten(start_dim=1)
        return self.predictor(torch.cat((points, state), dim=1)) + self.predictor_linear(state)

    def forward_with_prediction(self, image: torch.Tensor, state: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(action (B, action_dim), ŝ normalised (B, predicted_dim)); ŝ has no columns without a predictor."""
        points = self.feature_points(image).flatten(start_dim=1)
        if not self.predicted_dim:
            return self.head(torch.cat((points, state), dim=1)), points[:, :0]
        predicted = self.predictor(torch.cat((points, state), dim=1)) + self.predictor_linear(state)
        # Stopped gradient: the action loss trains the head alone; ŝ learns from its own regression.
        return self.head(torch.cat((predicted.detach(), state), dim=1)), predicted

    def forward(self, image: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """(B, C, H, W) uint8 and (B, state_dim) → (B, action_dim)."""
        return self.forward_with_prediction(image, state)[0]


def build_network(
    config: NetworkConfig,
    obs_dim: int,
    action_dim: int,
    image_shape: tuple[int, int, int] | None = None,
) -> nn.Module:
    """The network that ``config`` describes.

    Args:
        config: the network kind and sizes.
        obs_dim: the vector input: dO for "mlp", the joint-state size dS for "visuomotor".
        action_dim: dU.
        image_shape: (C, H, W); required for "visuomotor", must be None for "mlp".
    """
    if config.kind == "mlp":
        if image_shape is not None:
            raise ValueError("an 'mlp' network takes no image_shape; use kind='visuomotor' for images")
        return MLPPolicyNetwork(obs_dim, action_dim, config.hidden)
    if image_shape is None:
        raise ValueError("a 'visuomotor' network needs image_shape=(C, H, W)")
    return VisuomotorNetwork(
        image_shape,
        state_dim=obs_dim,
        action_dim=action_dim,
        conv_channels=config.conv_channels,
        first_stride=config.first_stride,
        num_kp=config.num_kp,
        temperature=config.temperature,
        learnable_temperature=config.learnable_temperature,
        hidden=config.hidden,
        kernel_size=config.kernel_size,
        predicted_dim=config.predicted_dim,
    )
