"""The adaptive moves (inference/sampler/adapt.py): the proposal, its Metropolis-Hastings
factor, invariance of the target, the fit and the switch between the phases.

That their posteriors match closed forms and quadrature is tests/test_calibration.py.
"""

from __future__ import annotations

import emcee
import numpy as np
import pytest
from scipy import stats

from bayes_tactile.inference.convergence import ensemble_ess
from bayes_tactile.inference.sampler import SamplerSettings, adapt


def _proposal(ndim=3, seed=0):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(ndim, ndim))
    chol = np.linalg.cholesky(a @ a.T + ndim * np.eye(ndim))
    return adapt.IndependenceMove(rng.normal(size=ndim), chol, df=5.0)


def _start(K, W, ndim, seed=0):
    return np.random.default_rng(seed).normal(size=(K * W, ndim))


def test_log_density_is_the_mixture_of_two_multivariate_t_up_to_a_constant():
    move = _proposal()
    x = np.random.default_rng(1).normal(size=(200, 3)) * 3
    scale = move.chol[0] @ move.chol[0].T
    w, c = adapt.WIDE_WEIGHT, adapt.WIDE_SCALE
    narrow = stats.multivariate_t(loc=move.mean[0], shape=scale, df=5.0).logpdf(x)
    wide = stats.multivariate_t(loc=move.mean[0], shape=c**2 * scale, df=5.0).logpdf(x)
    theirs = np.logaddexp(np.log(1 - w) + narrow, np.log(w) + wide)
    diff = move.log_density(x) - theirs
    np.testing.assert_allclose(diff, diff[0], rtol=0, atol=1e-11)


def test_draws_follow_the_proposal():
    """Squared Mahalanobis radius / ndim of a multivariate t(df) is F(ndim, df); of the
    mixture, (1 - w) F(r) + w F(r / c^2). KS test on 20,000 draws at the 0.1% level: a
    wrong scale (chisquare(df) not divided by df), a transposed Cholesky factor or the
    wide part left out fail it by orders of magnitude."""
    move = _proposal()
    random = np.random.RandomState(np.random.MT19937(3))
    y, _ = move.get_proposal(np.zeros((20_000, 3)), random)
    z = (y - move.mean[0]) @ np.linalg.inv(move.chol[0]).T
    r2 = np.sum(z * z, axis=1) / 3
    w, c = adapt.WIDE_WEIGHT, adapt.WIDE_SCALE
    f = stats.f(3, 5.0)

    def cdf(r):
        return (1 - w) * f.cdf(r) + w * f.cdf(r / c**2)

    assert stats.kstest(r2, cdf).pvalue > 1e-3


def test_a_target_equal_to_the_proposal_accepts_every_proposal():
    """With p = q the acceptance ratio p(y) q(x) / (p(x) q(y)) is 1: a factor of the wrong
    sign (log q(y) - log q(x)) would reject about half the proposals."""
    first, second = _proposal(seed=0), _proposal(seed=1)
    move = adapt.IndependenceMove(
        np.stack([first.mean[0], second.mean[0]]),
        np.stack([first.chol[0], second.chol[0]]),
        accepted=np.zeros(64),
    )
    sampler = emcee.EnsembleSampler(64, 3, move.log_density, moves=[(move, 1.0)], vectorize=True)
    state = sampler.run_mcmc(_start(2, 32, 3), 20)
    np.testing.assert_array_equal(move.accepted, 20)
    np.testing.assert_array_equal(state.log_prob, move.log_density(state.coords))


def test_the_second_phase_leaves_a_target_unlike_the_proposal_invariant():
    """Target N(0, I) in 2-D, proposals shifted by 0.7 and 0.6 times as wide, the moves
    of phase 2 (independence, DE, snooker). Mean and second moment equal the target's
    within 4 Monte Carlo standard errors (the ensemble ESS of the mean over every
    post-burn-in step); the factor's sign flipped gives a mean about 0.5, over 50
    standard errors away."""
    ndim, K, W = 2, 4, 32
    proposal = adapt.IndependenceMove(
        np.full((K, ndim), 0.7), np.tile(0.6 * np.eye(ndim), (K, 1, 1))
    )

    def target(x):
        return -0.5 * np.sum(x * x, axis=-1)

    sampler = emcee.EnsembleSampler(
        K * W, ndim, target, moves=adapt.second_phase_moves(proposal, K), vectorize=True
    )
    sampler.random_state = np.random.RandomState(5).get_state()
    steps = 4000
    sampler.run_mcmc(_start(K, W, ndim, seed=5), steps)
    chain = sampler.get_chain().reshape(steps, K, W, ndim).transpose(1, 0, 2, 3)
    kept = chain[:, 200:]
    for j in range(ndim):
        x = kept[..., j].reshape(K, -1)  # step-major within an ensemble
        ess_mean = ensemble_ess(x, W, "mean")
        ess_sq = ensemble_ess(x * x, W, "mean")
        assert abs(x.mean()) < 4 * x.std() / np.sqrt(ess_mean), j
        assert abs((x * x).mean() - 1) < 4 * (x * x).std() / np.sqrt(ess_sq), j


def test_phase_two_is_mostly_independence_steps():
    proposal = _proposal()
    moves = adapt.second_phase_moves(proposal, 1)
    assert [w for _, w in moves] == [0.75, 0.2, 0.05] and moves[0][0] is proposal
    assert [w for _, w in adapt.second_phase_moves(None, 1)] == [0.8, 0.2]


def test_fit_uses_the_second_half_of_the_first_phase():
    rng = np.random.default_rng(2)
    chains = rng.normal(size=(2, 400, 16, 3))
    chains[:, :150] += 100.0  # the first half of phase 1 is not used
    move = adapt.fit_proposals(chains, 300)
    assert move.df == adapt.DEGREES_OF_FREEDOM
    for k in range(2):
        x = chains[k, 150:300].reshape(-1, 3)
        np.testing.assert_array_equal(move.mean[k], x.mean(axis=0))
        np.testing.assert_allclose(move.chol[k] @ move.chol[k].T, np.cov(x.T), rtol=1e-12)


def test_walkers_that_did_not_spread_leave_differential_evolution_alone():
    chains = np.random.default_rng(3).normal(size=(2, 300, 16, 3))
    chains[1, ..., 2] = 1.0  # one parameter of one ensemble never moved: singular
    assert adapt.fit_proposals(chains, 300) is None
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


def test_thinning_keeps_at_most_max_kept_draws():
    """A short tau would keep 4 x 32 x (3000 - 340) / 17 = 20,000 draws: the thinning is
    raised to keep at most MAX_KEPT_DRAWS; a long tau keeps its own thinning."""
    from bayes_tactile.inference.sampler.checkpoint import EnsembleChain
    from bayes_tactile.inference.sampler.driver import SamplingResult
    from bayes_tactile.inference.sampler.kept import MAX_KEPT_DRAWS

    chains = [EnsembleChain(np.zeros((3000, 32, 2)), np.zeros((3000, 32)), np.zeros(32), None)]
    for tau, expected_thin in ((17.0, None), (80.0, 80)):
        result = SamplingResult(
            ("a", "b"), chains * 4, True, "converged", np.full((4, 2), tau), [], np.zeros(2), 0, 300
        )
        burn, thin = result.burn_and_thin()
        assert burn == 300 + int(np.ceil(2 * tau))
        kept = 4 * 32 * len(range(burn, 3000, thin))
        if expected_thin is None:
            assert kept <= MAX_KEPT_DRAWS < 4 * 32 * len(range(burn, 3000, thin - 1))
        else:
            assert thin == expected_thin
