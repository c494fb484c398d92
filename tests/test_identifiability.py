"""Tests of the contraction and constrained-direction analysis (known answers)."""

from __future__ import annotations

import numpy as np
import pytest

from bayes_tactile.inference import identifiability as ident

N = 40_000


def _draws(z: np.ndarray, mean: np.ndarray, sd: np.ndarray) -> dict[str, np.ndarray]:
    """Standardised columns (C1, C2, log q, gamma) to named SI-like draws."""
    x = mean + sd * z
    return {"C1": x[:, 0], "C2": x[:, 1], "q": np.exp(x[:, 2]), "gamma": x[:, 3]}


MEAN = np.array([1e5, -5e4, np.log(0.25), -0.3])
SD = np.array([1e6, 1e6, 1.5, 1.0])


def test_contraction_and_words():
    assert ident.contraction(1.0, 10.0) == pytest.approx(0.99)
    assert ident.contraction(2.0, 2.0) == 0.0
    assert np.isnan(ident.contraction(1.0, 0.0))
    assert ident.determined_by(0.95) == "the data"
    assert ident.determined_by(0.05) == "the prior"
    assert ident.determined_by(0.5) == "data and prior"
    assert ident.determined_by(float("nan")) == "not assessed"


def test_eigenvalues_and_directions_of_a_known_posterior():
    rng = np.random.default_rng(3)
    prior = _draws(rng.standard_normal((N, 4)), MEAN, SD)
    # Posterior in standardised coordinates: variances 1e-4, 1e-2, 0.3, 1 along a rotation.
    Q, _ = np.linalg.qr(rng.standard_normal((4, 4)))
    variances = np.array([1e-4, 1e-2, 0.3, 1.0])
    z = rng.standard_normal((N, 4)) * np.sqrt(variances) @ Q.T
    d = ident.constrained_directions(_draws(z, MEAN, SD), prior)
    assert d.coordinates == ("C1", "C2", "log q", "gamma")
    # Each variance estimate has relative sd sqrt(2/N) = 0.7%; allow about six of them
    # (two covariance estimates enter each ratio).
    np.testing.assert_allclose(d.variance_ratio, variances, rtol=0.05)
    for j in range(4):
        assert abs(d.vectors[:, j] @ Q[:, j]) > 0.99
    np.testing.assert_allclose(np.linalg.norm(d.vectors, axis=0), 1.0)
    np.testing.assert_allclose(d.contraction, 1.0 - d.variance_ratio)


def test_the_C1_minus_C2_ridge_is_named():
    rng = np.random.default_rng(4)
    prior = _draws(rng.standard_normal((N, 4)), MEAN, SD)
    z = rng.standard_normal((N, 4))
    z[:, 1] = z[:, 0] - 0.01 * rng.standard_normal(N)  # C1* - C2* fixed, C1* + C2* free
    z[:, 2:] *= 0.05  # log q and gamma fixed too
    d = ident.constrained_directions(_draws(z, MEAN, SD), prior)
    names = [d.name(j) for j in range(4)]
    assert names[-1] == "C1 + C2"  # the direction the data do not see: ratio near 2
    assert "C1 − C2 (mu0)" in names
    j = names.index("C1 − C2 (mu0)")
    a = d.vectors[:, j]
    assert a[0] == pytest.approx(1 / np.sqrt(2), abs=0.02)
    assert a[1] == pytest.approx(-1 / np.sqrt(2), abs=0.02)
    text = d.describe(j)
    assert text.startswith("0.7") and " C1* − 0.7" in text and text.endswith("C2*")
    assert d.variance_ratio[-1] > 1.0


def test_refuses_a_fixed_parameter():
    rng = np.random.default_rng(5)
    prior = _draws(rng.standard_normal((500, 4)), MEAN, SD)
    post = dict(prior)
    post["gamma"] = np.full(500, -0.3)
    with pytest.raises(ValueError, match="gamma"):
        ident.constrained_directions(post, prior)
