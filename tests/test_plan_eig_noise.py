"""The plan's EIG with the noise marginalised given the target, against exact quadrature.

A one-parameter belief with a parameter-dependent noise: ``a ~ N(0, 1)``, a noise
scale ``s`` with the prior ``1/s``, and two data points ``D = (0.4, -0.4)`` of
``N(a, s)``. The joint posterior is tabulated on a grid (its cells are the belief's
draws), and the EIG about ``a`` of one new reading ``y ~ N(a x, s)`` is integrated
over ``y`` on the same grid: ``I(a; y) = E log p(y | a) - E log p(y)`` with
``p(y | a) = sum_s p(s | a, D) N(y; a x, s)``. The noise grows with ``|a - 0|``
(Spearman 0.44 with ``|a|``, 0 with ``a``): the dependence a monotone check misses.
"""

import numpy as np
import pytest
from scipy import stats

from bayes_tactile.inference.likelihood import LikelihoodConfig
from bayes_tactile.inference.noise import NoiseModel
from bayes_tactile.workflows.plan.eig import NestedMC, ObservableArrays, posterior_noise_nodes

DATA = np.array([0.4, -0.4])
LIKELIHOOD = LikelihoodConfig((NoiseModel("F", family="normal", noise="absolute"),))
A = np.linspace(-4.0, 4.0, 161)
S = np.geomspace(0.02, 8.0, 120)
X = np.array([0.5, 2.0])  # the candidates: a reading's mean is a * x


class ToyPosterior:
    """The toy's log-posterior in the interface posterior_noise_nodes reads."""

    names = ("mu0", "sigma_F")
    likelihood = LIKELIHOOD
    fixed: dict = {}

    @staticmethod
    def natural_log_posterior(theta):
        a, s = theta[:, 0], theta[:, 1]
        return stats.norm.logpdf(a) - np.log(s) + stats.norm.logpdf(DATA[:, None], a, s).sum(0)


def _grid_posterior():
    """Mass of each (a, s) cell of the grid (s log-spaced: the cell's width is ~ s)."""
    a, s = A[:, None], S[None, :]
    log_p = stats.norm.logpdf(a) + stats.norm.logpdf(DATA[:, None, None], a, s).sum(0)
    p = np.exp(log_p - log_p.max())
    return p / p.sum()


def _exact_eig(P, x):
    """I(a; y) of one reading at ``x`` under the tabulated belief, by quadrature in y."""
    y = np.linspace(-40.0, 40.0, 1201)
    dy = y[1] - y[0]
    pa = P.sum(axis=1)
    p_y_a = np.zeros((A.size, y.size))
    for j, s in enumerate(S):
        p_y_a += (P[:, j] / pa)[:, None] * stats.norm.pdf(y[None, :], A[:, None] * x, s)
    p_y = pa @ p_y_a

    def plogp(p):
        return np.where(p > 0, p * np.log(np.where(p > 0, p, 1.0)), 0.0)

    return float((np.sum(pa[:, None] * plogp(p_y_a)) - np.sum(plogp(p_y))) * dy)


@pytest.fixture(scope="module")
def belief():
    P = _grid_posterior()
    rng = np.random.default_rng(1)
    cells = rng.choice(P.size, 3000, p=P.ravel())
    ia, js = np.unravel_index(cells, P.shape)
    return P, {"mu0": A[ia], "sigma_F": S[js]}


@pytest.mark.parametrize("c", [0, 1])
def test_eig_with_noise_given_target_matches_quadrature(belief, c):
    P, draws = belief
    exact = _exact_eig(P, X[c])
    nodes = posterior_noise_nodes(ToyPosterior(), draws)["F"]
    mean = draws["mu0"][:, None] * X[None, :]

    def estimate(with_nodes):
        obs = ObservableArrays(
            "F",
            mean,
            LIKELIHOOD.observables[0],
            draws["sigma_F"],
            None,
            nodes if with_nodes else None,
        )
        return NestedMC([obs], 1500, 1500, seed=3).evaluate([c])

    est = estimate(True)
    # Tolerance: 3 outer SEs (the outer draws are independent, so the mean's error is
    # normal with that SD) plus the nested estimator's O(1/M) upward bias, bounded by
    # the gap to the prior-contrastive estimate on the same draws.
    bias = est.eig - est.eig_lower
    assert abs(est.eig - exact) < 3 * est.se + bias, (est.eig, est.se, exact)
    # The noise taken independent of the target (the inner draws' noise) is low by
    # more than the error: the dependence is real and the test sees it.
    if c == 0:
        old = estimate(False)
        assert exact - old.eig > 4 * old.se, (old.eig, old.se, exact)
