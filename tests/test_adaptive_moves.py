"""The adaptive moves (inference/sampler/adapt.py): the proposal, its Metropolis-Hastings
factor, invariance of the target, the fit and the switch between the phases.

That the adaptive runs equal emcee driven plainly in two phases, bit for bit, is
tests/test_speed_equivalence.py (``test_run_ensembles_equals_emcee_run_ensemble_by_ensemble``);
that their posteriors match closed forms and quadrature, tests/test_calibration.py.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from bayes_tactile.inference.convergence import ensemble_ess
from bayes_tactile.inference.sampler import SamplerSettings, adapt
from bayes_tactile.inference.sampler.lockstep import lockstep_step
from bayes_tactile.inference.sampler.moves import DEMove, DESnookerMove, Ensemble


def _proposal(ndim=3, seed=0):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(ndim, ndim))
    chol = np.linalg.cholesky(a @ a.T + ndim * np.eye(ndim))
    return adapt.IndependenceMove(rng.normal(size=ndim), chol, df=5.0)


def _ensembles(K, W, ndim, moves, log_posterior, seed=0):
    coords = np.random.default_rng(seed).normal(size=(K, W, ndim))
    log_prob = np.empty((K, W))
    ensembles = []
    for k in range(K):
        random = np.random.RandomState(np.random.MT19937(seed + k))
        ensembles.append(Ensemble(moves(k), random, coords[k], log_prob[k]))
    log_prob[:] = log_posterior(coords.reshape(K * W, ndim)).reshape(K, W)
    return ensembles, coords, log_prob


def test_log_density_is_the_multivariate_t_up_to_a_constant():
    move = _proposal()
    x = np.random.default_rng(1).normal(size=(200, 3)) * 3
    scale = move.chol @ move.chol.T
    theirs = stats.multivariate_t(loc=move.mean, shape=scale, df=5.0).logpdf(x)
    diff = move.log_density(x) - theirs
    np.testing.assert_allclose(diff, diff[0], rtol=0, atol=1e-11)


def test_draws_follow_the_proposal():
    """Squared Mahalanobis radius / ndim of a multivariate t(df) is F(ndim, df).

    KS test on 20,000 draws at the 0.1% level: a wrong scale (chisquare(df) not
    divided by df) or a transposed Cholesky factor fail it by orders of magnitude.
    """
    move = _proposal()
    random = np.random.RandomState(np.random.MT19937(3))
    y, _ = move.get_proposal(np.zeros((20_000, 3)), [], random)
    z = (y - move.mean) @ np.linalg.inv(move.chol).T
    r2 = np.sum(z * z, axis=1) / 3
    assert stats.kstest(r2, stats.f(3, 5.0).cdf).pvalue > 1e-3


def test_a_target_equal_to_the_proposal_accepts_every_proposal():
    """With p = q the acceptance ratio p(y) q(x) / (p(x) q(y)) is 1: a factor of the wrong
    sign (log q(y) - log q(x)) would reject about half the proposals."""
    move = _proposal()
    ensembles, coords, log_prob = _ensembles(2, 32, 3, lambda k: [(move, 1.0)], move.log_density)
    accepted = np.zeros((2, 32), dtype=bool)
    for _ in range(20):
        lockstep_step(ensembles, move.log_density, accepted, coords, log_prob)
        assert accepted.all()
    np.testing.assert_array_equal(log_prob, move.log_density(coords))


def test_a_proposal_unlike_the_target_leaves_the_target_invariant():
    """Target N(0, I) in 2-D, proposal shifted by 0.7 and 0.6 times as wide, mixed with
    DE as the adaptive phase 2 is. Mean and variance equal the target's within 4 Monte
    Carlo standard errors (the ensemble ESS of every post-burn-in step); the factor's sign
    flipped gives mean 0.4-0.5 and variance 0.5, over 10 standard errors away."""
    ndim, K, W = 2, 4, 32
    proposal = adapt.IndependenceMove(np.full(ndim, 0.7), 0.6 * np.eye(ndim), df=5.0)

    def target(x):
        return -0.5 * np.sum(x * x, axis=-1)

    def moves(k):
        return [(DEMove(), 0.2), (DESnookerMove(), 0.05), (proposal, 0.75)]

    ensembles, coords, log_prob = _ensembles(K, W, ndim, moves, target, seed=5)
    accepted = np.zeros((K, W), dtype=bool)
    steps = 4000
    chain = np.empty((K, steps, W, ndim))
    for i in range(steps):
        lockstep_step(ensembles, target, accepted, coords, log_prob)
        chain[:, i] = coords
    kept = chain[:, 200:]
    for j in range(ndim):
        x = kept[..., j].reshape(K, -1)  # step-major within an ensemble
        ess_mean = ensemble_ess(x, W, "mean")
        ess_sq = ensemble_ess(x * x, W, "mean")
        assert abs(x.mean()) < 4 * x.std() / np.sqrt(ess_mean), j
        assert abs((x * x).mean() - 1) < 4 * (x * x).std() / np.sqrt(ess_sq), j


def test_fit_uses_the_second_half_of_the_first_phase():
    rng = np.random.default_rng(2)
    chain = rng.normal(size=(400, 16, 3))
    chain[:150] += 100.0  # the first half of phase 1 is not used
    moves = adapt.adapted_moves(chain, 300)
    (de, w_de), (snooker, w_sn), (t, w_t) = moves
    assert isinstance(de, DEMove) and isinstance(snooker, DESnookerMove)
    assert (w_de, w_sn, w_t) == pytest.approx((0.2, 0.05, 0.75))
    x = chain[150:300].reshape(-1, 3)
    np.testing.assert_array_equal(t.mean, x.mean(axis=0))
    np.testing.assert_allclose(t.chol @ t.chol.T, np.cov(x.T), rtol=1e-12)


def test_walkers_that_did_not_spread_keep_differential_evolution_alone():
    chain = np.random.default_rng(3).normal(size=(300, 16, 3))
    chain[..., 2] = 1.0  # one parameter never moved: singular covariance
    moves = adapt.adapted_moves(chain, 300)
    assert [type(m) for m, _ in moves] == [DEMove, DESnookerMove]
    assert adapt.fit_independence_move(np.full((10, 3), np.nan)) is None


@pytest.mark.parametrize(
    "settings, adapt_at",
    [
        ({}, 300),
        ({"moves": "de-snooker"}, 0),
        ({"moves": "stretch"}, 0),
        ({"adapt_steps": 500, "max_steps": 600, "chunk": 100}, 500),
        ({"adapt_steps": 500, "max_steps": 599, "chunk": 100}, 0),
    ],
)
def test_adaptation_step_follows_the_settings(settings, adapt_at):
    """A cap that leaves no check_every steps after adapt_steps keeps de-snooker throughout."""
    assert SamplerSettings(**settings).adapt_at == adapt_at
