"""The batched Nelder-Mead of the MAP search (bayes_tactile.inference.optimise)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import optimize

from bayes_tactile.inference.optimise import nelder_mead


def rosenbrock(x: np.ndarray) -> np.ndarray:
    x = np.atleast_2d(x)
    return np.sum(100.0 * (x[:, 1:] - x[:, :-1] ** 2) ** 2 + (1.0 - x[:, :-1]) ** 2, axis=1)


def quadratic(x: np.ndarray) -> np.ndarray:
    """A correlated quadratic with its minimum 0 at (1, -2, 3)."""
    A = np.array([[4.0, 1.9, 0.0], [1.9, 1.0, 0.3], [0.0, 0.3, 2.0]])
    d = np.atleast_2d(x) - np.array([1.0, -2.0, 3.0])
    return np.einsum("mi,ij,mj->m", d, A, d)


@pytest.mark.parametrize("n", [2, 6])
def test_reaches_the_rosenbrock_minimum(n):
    starts = np.random.default_rng(3).normal(size=(3, n)) * 0.5 + 1.0
    result = nelder_mead(rosenbrock, starts)
    assert result.converged.all()
    # xatol 1e-8 stops the simplex within about 1e-7 of the minimum of this valley.
    np.testing.assert_allclose(result.x, 1.0, atol=1e-6)
    assert np.all(result.fun < 1e-12)


def test_quadratic_minimum():
    result = nelder_mead(quadratic, np.array([[0.0, 0.0, 0.0], [5.0, 5.0, -5.0]]))
    np.testing.assert_allclose(result.x, [[1.0, -2.0, 3.0]] * 2, atol=1e-7)


def test_each_start_as_scipy_adaptive_nelder_mead():
    """The same algorithm as scipy's: the same local minimum, the same value to rounding."""
    starts = np.random.default_rng(1).normal(size=(4, 6))
    result = nelder_mead(rosenbrock, starts)
    for x0, x, fun in zip(starts, result.x, result.fun, strict=True):
        ref = optimize.minimize(
            lambda z: rosenbrock(z)[0],
            x0,
            method="Nelder-Mead",
            options={"maxiter": 24000, "xatol": 1e-8, "fatol": 1e-10, "adaptive": True},
        )
        # One start of these ends in Rosenbrock's other local minimum (f = 3.97) for both.
        np.testing.assert_allclose(x, ref.x, atol=1e-6)
        assert fun == pytest.approx(ref.fun, abs=1e-12)


def test_a_start_does_not_depend_on_the_batch():
    starts = np.random.default_rng(2).normal(size=(3, 4))
    together = nelder_mead(rosenbrock, starts)
    for i in range(3):
        alone = nelder_mead(rosenbrock, starts[i : i + 1])
        np.testing.assert_array_equal(alone.x[0], together.x[i])
        assert alone.fun[0] == together.fun[i]


def test_calls_are_batched():
    calls = []

    def counted(x):
        calls.append(len(x))
        return rosenbrock(x)

    result = nelder_mead(counted, np.random.default_rng(4).normal(size=(4, 3)))
    # One call for the initial simplices, then at most three per iteration.
    assert len(calls) <= 1 + 3 * result.iterations
    assert max(calls) == 4 * 4  # the initial simplices: 4 starts of n + 1 = 4 vertices


def test_iteration_cap():
    result = nelder_mead(rosenbrock, np.zeros((2, 6)), max_iterations=5)
    assert result.iterations == 5
    assert not result.converged.any()


def test_find_map_finds_a_known_mode():
    """The MAP search (batched starts from prior draws) on a correlated Gaussian."""
    from bayes_tactile.inference.sampler import find_map

    mode = np.array([2.0e5, -1.0e5, 0.25, -0.27])
    scale = np.array([1.0e4, 1.0e4, 0.01, 0.05])
    corr = np.array([[1, 0.95, 0, 0], [0.95, 1, 0, 0], [0, 0, 1, -0.6], [0, 0, -0.6, 1]])
    precision = np.linalg.inv(corr)

    def log_posterior(x):
        d = (np.atleast_2d(x) - mode) / scale
        return -0.5 * np.einsum("mi,ij,mj->m", d, precision, d)

    prior_samples = np.random.default_rng(5).normal(size=(2000, 4)) * scale * 20 + mode
    found = find_map(log_posterior, prior_samples)
    # The stopping test is xatol 1e-8 in prior-scaled units (about 20 scale here).
    np.testing.assert_allclose((found - mode) / scale, 0.0, atol=1e-5)
