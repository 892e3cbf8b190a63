"""The C-step and the dynamics refit give the results pinned before they were made faster, to 1e-9 relative.

tests/data/cstep_dynamics_reference.npz holds small fixed inputs and what the code computed from them at
commit f98da1e (tests/data/make_cstep_dynamics_reference.py wrote it): the η search's controllers (K, k, Σ,
its Cholesky factor and inverse), η, KL, pass counts and marginals for four solves (cold, warm-started,
with an entropy weight, with a tight tolerance), and after each of four dynamics-prior updates (cold and
warm-started EM) the mixture, the joint fit and the models at two ridges with their spread check.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).with_name("data")
_spec = importlib.util.spec_from_file_location("make_reference", DATA / "make_cstep_dynamics_reference.py")
make_reference = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(make_reference)

RELATIVE = 1e-9


@pytest.fixture(scope="module")
def reference():
    with np.load(DATA / "cstep_dynamics_reference.npz") as arrays:
        return dict(arrays)


def _inputs(reference, group: str) -> dict[str, np.ndarray]:
    prefix = f"in/{group}/"
    return {key[len(prefix):]: value for key, value in reference.items() if key.startswith(prefix)}


def _assert_matches(actual: dict[str, np.ndarray], reference, group: str) -> None:
    prefix = f"out/{group}/"
    expected = {key[len(prefix):]: value for key, value in reference.items() if key.startswith(prefix)}
    assert sorted(actual) == sorted(expected)
    for name, value in expected.items():
        got = np.asarray(actual[name])
        assert got.shape == value.shape, name
        if value.dtype.kind in "biu":  # pass counts, convergence flags: exactly
            np.testing.assert_array_equal(got, value, err_msg=name)
        else:  # relative to the array's scale, so that entries near zero are not held to 1e-9 of themselves
            scale = float(np.abs(value).max())
            np.testing.assert_allclose(got, value, rtol=RELATIVE, atol=RELATIVE * scale, err_msg=name)


def test_cstep_matches_the_pinned_reference(reference):
    _assert_matches(make_reference.cstep_outputs(_inputs(reference, "cstep")), reference, "cstep")


def test_dynamics_refit_matches_the_pinned_reference(reference):
    _assert_matches(make_reference.dynamics_outputs(_inputs(reference, "dynamics")), reference, "dynamics")


def test_the_comparison_can_fail(reference):
    """A change of 1e-8 relative in one controller gain is caught."""
    outputs = make_reference.cstep_outputs(_inputs(reference, "cstep"))
    outputs["warm/K"] = outputs["warm/K"].copy()
    outputs["warm/K"][1, 5, 0, 2] += 1e-8 * np.abs(outputs["warm/K"]).max()
    with pytest.raises(AssertionError, match="warm/K"):
        _assert_matches(outputs, reference, "cstep")


@pytest.mark.parametrize("max_iterations", [1, 3, 100])
def test_warm_started_em_is_scikit_learns(max_iterations):
    """The vectorised warm-started EM gives scikit-learn's GaussianMixture fit from the same start."""
    import warnings

    from sklearn.exceptions import ConvergenceWarning
    from sklearn.mixture import GaussianMixture

    from gps.dynamics.gmm import GaussianMixtureModel

    rng = np.random.default_rng(3)
    centres = 3.0 * rng.normal(size=(5, 9))
    points = (centres[rng.integers(0, 5, size=600)] + rng.normal(size=(600, 9)) @ (0.3 * rng.normal(size=(9, 9))))
    start = GaussianMixtureModel.fit(points[:300], 5, seed=1)  # a different fit, as the last iteration's would be
    ours = GaussianMixtureModel.fit(points, 5, seed=2, previous=start, max_iterations=max_iterations)
    chol = start.precision_cholesky
    precisions = chol @ np.swapaxes(chol, 1, 2)
    reference = GaussianMixture(n_components=5, covariance_type="full", max_iter=max_iterations, tol=1e-3,
                                reg_covar=1e-6, weights_init=start.weights / start.weights.sum(),
                                means_init=start.means, precisions_init=0.5 * (precisions + np.swapaxes(precisions, 1, 2)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        reference.fit(points)
    for name, expected in (("weights", reference.weights_), ("means", reference.means_),
                           ("covariances", reference.covariances_)):
        np.testing.assert_allclose(getattr(ours, name), expected, rtol=RELATIVE,
                                   atol=RELATIVE * np.abs(expected).max(), err_msg=name)
