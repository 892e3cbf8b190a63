"""SpatialSoftmax: coordinates on non-square maps, shapes, learnable temperature."""

from __future__ import annotations

import pytest
import torch

from gps.policy_opt.spatial_softmax import SpatialSoftmax

HEIGHT, WIDTH = 5, 9


def _hot_pixel_maps(channels: int, pixels: list[tuple[int, int]]) -> torch.Tensor:
    """(1, C, H, W) maps, very negative except one large value per channel at (row, col)."""
    maps = torch.full((1, channels, HEIGHT, WIDTH), -1e4)
    for channel, (row, col) in enumerate(pixels):
        maps[0, channel, row, col] = 1e4
    return maps


def test_hot_pixel_gives_its_column_as_x_and_row_as_y_on_a_non_square_map():
    pixels = [(0, 0), (4, 8), (1, 6), (3, 2)]
    layer = SpatialSoftmax((len(pixels), HEIGHT, WIDTH))
    points = layer(_hot_pixel_maps(len(pixels), pixels))
    assert points.shape == (1, len(pixels), 2)
    for channel, (row, col) in enumerate(pixels):
        expected_x = -1.0 + 2.0 * col / (WIDTH - 1)
        expected_y = -1.0 + 2.0 * row / (HEIGHT - 1)
        assert points[0, channel, 0].item() == pytest.approx(expected_x, abs=1e-6)
        assert points[0, channel, 1].item() == pytest.approx(expected_y, abs=1e-6)


def test_uniform_map_gives_the_centre():
    layer = SpatialSoftmax((2, HEIGHT, WIDTH))
    points = layer(torch.zeros(3, 2, HEIGHT, WIDTH))
    assert torch.allclose(points, torch.zeros(3, 2, 2), atol=1e-6)


def test_high_temperature_pulls_points_towards_the_centre():
    maps = torch.zeros(1, 1, HEIGHT, WIDTH)
    maps[0, 0, 4, 8] = 3.0
    sharp = SpatialSoftmax((1, HEIGHT, WIDTH), temperature=0.01)(maps)
    soft = SpatialSoftmax((1, HEIGHT, WIDTH), temperature=100.0)(maps)
    assert torch.allclose(sharp, torch.tensor([[[1.0, 1.0]]]), atol=1e-4)
    assert soft.abs().max() < 0.05


@pytest.mark.parametrize("num_kp, expected", [(None, (6, 2)), (4, (4, 2))])
def test_output_shape_with_and_without_keypoint_conv(num_kp, expected):
    layer = SpatialSoftmax((6, HEIGHT, WIDTH), num_kp=num_kp)
    assert layer.output_shape() == expected
    assert layer(torch.randn(3, 6, HEIGHT, WIDTH)).shape == (3, *expected)


def test_gradients_reach_a_learnable_temperature_and_it_stays_positive():
    layer = SpatialSoftmax((3, HEIGHT, WIDTH), num_kp=2, temperature=0.5, learnable_temperature=True)
    assert layer.temperature.item() == pytest.approx(0.5)
    assert any(p is layer.log_temperature for p in layer.parameters())
    layer(torch.randn(2, 3, HEIGHT, WIDTH)).square().sum().backward()
    assert layer.log_temperature.grad is not None and layer.log_temperature.grad.abs() > 0
    with torch.no_grad():
        layer.log_temperature.fill_(-50.0)
    assert layer.temperature.item() > 0


def test_fixed_temperature_is_not_a_parameter():
    layer = SpatialSoftmax((3, HEIGHT, WIDTH), temperature=2.0)
    assert not any(p is layer.log_temperature for p in layer.parameters())
    assert "log_temperature" in layer.state_dict()


def test_rejects_bad_arguments():
    with pytest.raises(ValueError):
        SpatialSoftmax((3, HEIGHT, WIDTH), temperature=0.0)
    with pytest.raises(ValueError):
        SpatialSoftmax((3, HEIGHT))
