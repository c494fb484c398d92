"""The MAP search (bayes_tactile.inference.sampler.find_map, scipy's BFGS)."""

import numpy as np
import pytest

from bayes_tactile.inference.sampler import find_map


def test_find_map_finds_a_known_mode():
    """The MAP search (starts from the best prior draws) on a correlated Gaussian."""
    mode = np.array([2.0e5, -1.0e5, 0.25, -0.27])
    scale = np.array([1.0e4, 1.0e4, 0.01, 0.05])
    corr = np.array([[1, 0.95, 0, 0], [0.95, 1, 0, 0], [0, 0, 1, -0.6], [0, 0, -0.6, 1]])
    precision = np.linalg.inv(corr)

    def log_posterior(x):
        d = (np.atleast_2d(x) - mode) / scale
        return -0.5 * np.einsum("mi,ij,mj->m", d, precision, d)

    prior_samples = np.random.default_rng(5).normal(size=(2000, 4)) * scale * 20 + mode
    found = find_map(log_posterior, prior_samples)
    # BFGS stops at a gradient norm of 1e-5 in prior-scaled units (about 20 scale
    # here), where the curvature is at least 400: within about 3e-8 of the mode.
    np.testing.assert_allclose((found - mode) / scale, 0.0, atol=1e-5)


def test_a_prior_with_no_finite_draw_is_refused():
    def log_posterior(x):
        return np.full(len(x), -np.inf)

    with pytest.raises(RuntimeError, match="no prior draw has a finite log-posterior"):
        find_map(log_posterior, np.zeros((10, 2)))
