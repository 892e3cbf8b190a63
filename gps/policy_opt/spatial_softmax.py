"""Spatial softmax: feature maps to expected image coordinates (feature points).

Levine, Finn, Darrell & Abbeel (JMLR 2016), §4; the signature follows
robomimic's ``SpatialSoftmax`` so that it composes with any conv backbone.
"""

from __future__ import annotations

import math

import torch
from torch import nn


class SpatialSoftmax(nn.Module):
    """Per channel, a softmax over all H×W positions and the expected (x, y) under it.

    For channel c with activations a_c (H, W), the attention is
    s_c = softmax(a_c / τ) over all H·W positions, and the feature point is
    (E[x], E[y]) under s_c, where x ∈ [−1, 1] runs along the width (columns,
    left to right) and y ∈ [−1, 1] along the height (rows, top to bottom):
    pixel (row, col) sits at x = −1 + 2·col/(W−1), y = −1 + 2·row/(H−1).

    Args:
        input_shape: (C, H, W) of the incoming feature maps.
        num_kp: number of keypoint channels K; if given, a 1×1 convolution maps
            the C input channels to K first; if None, K = C and no conv is used.
        temperature: the softmax temperature τ > 0 (its initial value if learnable).
        learnable_temperature: learn τ (as log τ, so it stays positive).

    Shape:
        input (B, C, H, W) float → output (B, K, 2), last axis (x, y).
    """

    def __init__(
        self,
        input_shape: tuple[int, int, int],
        num_kp: int | None = None,
        temperature: float = 1.0,
        learnable_temperature: bool = False,
    ) -> None:
        super().__init__()
        if len(input_shape) != 3 or any(int(d) <= 0 for d in input_shape):
            raise ValueError(f"input_shape must be (C, H, W) with positive sizes, got {input_shape}")
        if num_kp is not None and int(num_kp) <= 0:
            raise ValueError(f"num_kp must be positive or None, got {num_kp}")
        if not temperature > 0.0 or not math.isfinite(temperature):
            raise ValueError(f"temperature must be a positive finite number, got {temperature}")
        channels, height, width = (int(d) for d in input_shape)
        self.input_shape = (channels, height, width)
        self.num_kp = channels if num_kp is None else int(num_kp)
        # Identity rather than None keeps the module scriptable without Optional branches.
        self.keypoint_conv: nn.Module = (
            nn.Identity() if num_kp is None else nn.Conv2d(channels, self.num_kp, kernel_size=1)
        )
        log_temperature = torch.tensor(math.log(temperature), dtype=torch.float32)
        if learnable_temperature:
            self.log_temperature = nn.Parameter(log_temperature)
        else:
            self.register_buffer("log_temperature", log_temperature)
        # Pixel (row, col) → (x, y): x from the column index, y from the row index.
        ys, xs = torch.meshgrid(
            torch.linspace(-1.0, 1.0, height), torch.linspace(-1.0, 1.0, width), indexing="ij"
        )
        self.register_buffer("pos_x", xs.reshape(1, 1, height * width))
        self.register_buffer("pos_y", ys.reshape(1, 1, height * width))

    @property
    def temperature(self) -> torch.Tensor:
        """τ, a scalar tensor (differentiable when learnable)."""
        return self.log_temperature.exp()

    def output_shape(self) -> tuple[int, int]:
        """(K, 2)."""
        return (self.num_kp, 2)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        """Feature points (B, K, 2) as (x, y) from feature maps (B, C, H, W)."""
        keypoint_maps = self.keypoint_conv(features)
        batch, num_kp = keypoint_maps.shape[0], keypoint_maps.shape[1]
        logits = keypoint_maps.reshape(batch, num_kp, -1) / self.log_temperature.exp()
        attention = torch.softmax(logits, dim=-1)
        expected_x = (attention * self.pos_x).sum(dim=-1)
        expected_y = (attention * self.pos_y).sum(dim=-1)
        return torch.stack((expected_x, expected_y), dim=-1)
