"""The adaptive moves (inference/sampler/adapt.py): the proposal, its Metropolis-Hastings
factor, invariance of the target, the fit and the switch between the phases.

That the adaptive runs equal emcee driven plainly in two phases, bit for bit, is
tests/test_speed_equivalence.py (``test_run_ensembles_equals_emcee_run_ensemble_by_ensemble``);
that their posteriors match closed forms and quadrature, tests/test_calibration.py.
"""

from __future__ import annotations

import types

import numpy as np
import pytest
from scipy import stats

from bayes_tactile.inference.convergence import ensemble_ess
from bayes_tactile.inference.sampler import SamplerSettings, adapt
from bayes_tactile.inference.sampler.lockstep import SecondPhase
from bayes_tactile.inference.sampler.moves import Ensemble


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


def test_log_density_is_the_mixture_of_two_multivariate_t_up_to_a_constant():
    move = _proposal()
    x = np.random.default_rng(1).normal(size=(200, 3)) * 3
    scale = move.chol @ move.chol.T
    w, c = adapt.WIDE_WEIGHT, adapt.WIDE_SCALE
    narrow = stats.multivariate_t(loc=move.mean, shape=scale, df=5.0).logpdf(x)
    wide = stats.multivariate_t(loc=move.mean, shape=c**2 * scale, df=5.0).logpdf(x)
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
    y, _ = move.get_proposal(np.zeros((20_000, 3)), [], random)
    z = (y - move.mean) @ np.linalg.inv(move.chol).T
    r2 = np.sum(z * z, axis=1) / 3
    w, c = adapt.WIDE_WEIGHT, adapt.WIDE_SCALE
    f = stats.f(3, 5.0)

    def cdf(r):
        return (1 - w) * f.cdf(r) + w * f.cdf(r / c**2)

    assert stats.kstest(r2, cdf).pvalue > 1e-3


def test_a_target_equal_to_the_proposal_accepts_every_proposal():
    """With p = q the acceptance ratio p(y) q(x) / (p(x) q(y)) is 1: a factor of the wrong
    sign (log q(y) - log q(x)) would reject about half the proposals."""
    moves = [_proposal(seed=k) for k in range(2)]
    proposals = adapt.Proposals(moves)

    def target(x):  # each ensemble's own proposal density, ensembles of 32 rows
        x = x.reshape(2, 32, 3)
        return proposals.log_density(x).reshape(-1)

    ensembles, coords, log_prob = _ensembles(2, 32, 3, lambda k: None, target)
    accepted = np.zeros((2, 32), dtype=bool)
    randoms = [e.random for e in ensembles]
    for _ in range(20):
        proposals.step(randoms, target, accepted, coords, log_prob)
        assert accepted.all()
    np.testing.assert_array_equal(log_prob.reshape(-1), target(coords))
    # The kept log-density of the current walkers is what a fresh evaluation gives.
    np.testing.assert_array_equal(proposals.current, proposals.log_density(coords))


def test_the_second_phase_leaves_a_target_unlike_the_proposal_invariant():
    """Target N(0, I) in 2-D, proposals shifted by 0.7 and 0.6 times as wide, the cycle of
    phase 2 (independence, DE, snooker). Mean and second moment equal the target's
    within 4 Monte Carlo standard errors (the ensemble ESS of the mean over every
    post-burn-in step); the factor's sign flipped gives a mean about 0.5, over 50
    standard errors away."""
    ndim, K, W = 2, 4, 32
    proposals = adapt.Proposals(
        [adapt.IndependenceMove(np.full(ndim, 0.7), 0.6 * np.eye(ndim)) for _ in range(K)]
    )

    def target(x):
        return -0.5 * np.sum(x * x, axis=-1)

    ensembles, coords, log_prob = _ensembles(K, W, ndim, lambda k: None, target, seed=5)
    lockstep = types.SimpleNamespace(
        ensembles=ensembles,
        log_posterior=target,
        step_accepted=np.zeros((K, W), dtype=bool),
        coords=coords,
        log_prob=log_prob,
    )
    second = SecondPhase(proposals)
    steps = 4000
    chain = np.empty((K, steps, W, ndim))
    for i in range(steps):
        second.step(i, lockstep)
        chain[:, i] = coords
    kept = chain[:, 200:]
    for j in range(ndim):
        x = kept[..., j].reshape(K, -1)  # step-major within an ensemble
        ess_mean = ensemble_ess(x, W, "mean")
        ess_sq = ensemble_ess(x * x, W, "mean")
        assert abs(x.mean()) < 4 * x.std() / np.sqrt(ess_mean), j
        assert abs((x * x).mean() - 1) < 4 * (x * x).std() / np.sqrt(ess_sq), j


def test_the_cycle_is_three_independence_steps_in_four():
    counts = {kind: adapt.CYCLE.count(kind) for kind in set(adapt.CYCLE)}
    assert counts == {"t": 15, "de": 4, "snooker": 1}
    assert [adapt.cycle_move(i) for i in (0, 3, 19, 20, 23)] == ["t", "de", "snooker", "t", "de"]


def test_fit_uses_the_second_half_of_the_first_phase():
    rng = np.random.default_rng(2)
    chains = rng.normal(size=(2, 400, 16, 3))
    chains[:, :150] += 100.0  # the first half of phase 1 is not used
    proposals = adapt.fit_proposals(chains, 300)
    for k, move in enumerate(proposals.moves):
        x = chains[k, 150:300].reshape(-1, 3)
        np.testing.assert_array_equal(move.mean, x.mean(axis=0))
        np.testing.assert_allclose(move.chol @ move.chol.T, np.cov(x.T), rtol=1e-12)
        assert move.df == adapt.DEGREES_OF_FREEDOM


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
    from bayes_tactile.inference.sampler.driver import MAX_KEPT_DRAWS, SamplingResult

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
