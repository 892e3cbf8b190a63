import numpy as np
import pytest

from gps.noise import make_noise


def test_shape_and_determinism():
    a = make_noise(np.random.default_rng(3), 4, 50, 7, 1.5)
    b = make_noise(np.random.default_rng(3), 4, 50, 7, 1.5)
    assert a.shape == (4, 50, 7) and a.dtype == np.float64
    np.testing.assert_array_equal(a, b)


def test_unit_variance_per_series_after_smoothing():
    noise = make_noise(np.random.default_rng(0), 6, 100, 3, 2.0)
    np.testing.assert_allclose(noise.std(axis=1), 1.0, rtol=1e-12)


def test_smoothing_correlates_neighbouring_steps():
    white = make_noise(np.random.default_rng(1), 50, 100, 2, 0.0)
    smooth = make_noise(np.random.default_rng(1), 50, 100, 2, 2.0)

    def lag1(x):
        return np.mean(np.sum(x[:, 1:] * x[:, :-1], axis=1) / np.sum(x * x, axis=1))

    assert abs(lag1(white)) < 0.05
    assert lag1(smooth) > 0.7


def test_zero_smoothing_is_plain_standard_normal():
    np.testing.assert_array_equal(
        make_noise(np.random.default_rng(5), 2, 10, 3, 0.0),
        np.random.default_rng(5).standard_normal((2, 10, 3)),
    )


@pytest.mark.parametrize("kwargs", [dict(N=0), dict(T=-1), dict(dU=2.5), dict(smoothing=-1.0)])
def test_rejects_bad_arguments(kwargs):
    args = dict(N=2, T=10, dU=3, smoothing=1.0) | kwargs
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        make_noise(np.random.default_rng(0), **args)
