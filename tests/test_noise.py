import numpy as np
import pytest

from gps.noise import make_noise, smoothing_filter


def test_shape_and_determinism():
    a = make_noise(np.random.default_rng(3), 4, 50, 7, 1.5)
    b = make_noise(np.random.default_rng(3), 4, 50, 7, 1.5)
    assert a.shape == (4, 50, 7) and a.dtype == np.float64
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("T, smoothing", [(100, 1.5), (100, 2.0), (5, 3.0), (2, 0.7)])
def test_filter_gives_unit_variance_at_every_step(T, smoothing):
    """Var ε_t = Σ_s A_ts² = 1 exactly, the ends of the horizon included (where a renormalised
    nearest-edge filter gives about 2.5 at σ = 1.5)."""
    A = smoothing_filter(T, smoothing)
    np.testing.assert_allclose((A ** 2).sum(axis=1), 1.0, rtol=1e-12)


def test_sampled_variance_is_one_at_the_ends_too():
    noise = make_noise(np.random.default_rng(0), 4000, 100, 5, 1.5)
    variance = noise.var(axis=(0, 2))  # 20,000 draws per step: standard error ≈ 0.01
    assert np.all(np.abs(variance - 1.0) < 0.05), variance[[0, 1, 50, 98, 99]]


def test_filter_is_the_gaussian_in_the_interior():
    """Away from the edges a row is the normalised Gaussian kernel centred on its step."""
    A = smoothing_filter(60, 2.0)
    offsets = np.arange(-8, 9)
    kernel = np.exp(-0.5 * (offsets / 2.0) ** 2)
    np.testing.assert_allclose(A[30, 22:39], kernel / np.linalg.norm(kernel), rtol=1e-6)
    assert np.all(A[30, :22] == 0) and np.all(A[30, 39:] == 0)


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
