"""The ensemble ESS is right where the walker average has a slow mode.

A posterior's ensemble can move its centre of mass far more slowly than a single
walker decorrelates: on the paper's posterior the walker average of q has an
autocorrelation time several times a walker's, and the few dozen steps that thinning
by the walkers' tau keeps cannot resolve it (docs/explanation/convergence.md).

Here the chains are synthetic with an exact answer: each walker is a shared slow
AR(1) (tau 1,500 steps, variance 0.01) plus its own AR(1) (tau 50, variance 1), 4
ensembles x 32 walkers x 2,500 post-burn-in steps kept every 50 (as a run thins by
tau), so the variance of the mean of the kept draws is known in closed form. Over R
replicates the mean of the reported variances ``sd^2 / ESS`` must match it: their
ratio lies within 2.58 standard errors of 1 (99%), the standard error being the
replicates' own spread over sqrt(R) (about 3% for R = 400).

Estimating the walker average's autocorrelation on the kept steps alone (as 0.3.0
did, which also split the chains twice) overstates the ESS here by about 1.2x (1.15-1.32 over seeds 1-4 at R = 200),
outside the band; estimating it on every step and reading it at the thinning lags
gives 0.98-1.13 on the same seeds.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import lfilter
from scipy.special import ndtri

from bayes_tactile.inference.convergence import ensemble_bulk_tail_ess, ensemble_ess

K, STEPS, WALKERS, THIN, R = 4, 2500, 32, 50, 400
SLOW_TAU, SLOW_VAR, FAST_TAU = 1500.0, 0.01, 50.0


def _ar1(rng: np.random.Generator, tau: float, variance: float, shape) -> np.ndarray:
    """Stationary AR(1) series along the last axis with integrated time ``tau``."""
    phi = (tau - 1.0) / (tau + 1.0)
    noise = rng.normal(size=shape) * np.sqrt(variance * (1.0 - phi**2))
    start = rng.normal(size=shape[:-1]) * np.sqrt(variance)
    return lfilter([1.0], [1.0, -phi], noise, axis=-1, zi=(phi * start)[..., None])[0]


def _variance_of_kept_mean(tau: float, variance: float, n: int) -> float:
    """Exact variance of the mean of n values of that AR(1) taken every THIN steps."""
    phi = ((tau - 1.0) / (tau + 1.0)) ** THIN
    k = np.arange(1, n)
    return variance / n * (1.0 + 2.0 * np.sum((1.0 - k / n) * phi**k))


def test_reported_mcse_is_right_for_a_slow_ensemble_mode():
    n_kept = -(-STEPS // THIN)
    exact = _variance_of_kept_mean(SLOW_TAU, SLOW_VAR, n_kept) / K + _variance_of_kept_mean(
        FAST_TAU, 1.0, n_kept
    ) / (K * WALKERS)
    rng = np.random.default_rng(1)
    every_step, kept_only = [], []
    for _ in range(R):
        slow = _ar1(rng, SLOW_TAU, SLOW_VAR, (K, 1, STEPS))
        own = _ar1(rng, FAST_TAU, 1.0, (K, WALKERS, STEPS))
        x = np.swapaxes(slow + own, 1, 2)  # (ensembles, steps, walkers)
        kept = x[:, ::THIN]
        variance = kept.var()
        every_step.append(variance / ensemble_ess(x.reshape(K, -1), WALKERS, "mean", thin=THIN))
        kept_only.append(variance / ensemble_ess(kept.reshape(K, -1), WALKERS, "mean"))
    every_step, kept_only = np.array(every_step), np.array(kept_only)
    se = every_step.std(ddof=1) / np.sqrt(R) / every_step.mean()
    lo, hi = 1.0 - 2.58 * se, 1.0 + 2.58 * se
    assert lo <= exact / every_step.mean() <= hi, (exact / every_step.mean(), lo, hi)
    assert exact / kept_only.mean() > hi, (exact / kept_only.mean(), hi)


def test_without_thinning_it_is_arviz_ess_of_the_walker_average():
    import arviz as az

    rng = np.random.default_rng(2)
    x = np.swapaxes(_ar1(rng, 20.0, 1.0, (K, 1, 400)) + _ar1(rng, 5.0, 1.0, (K, 8, 400)), 1, 2)
    g = x.mean(axis=2)
    # ArviZ's "mean" ESS splits each chain in halves itself, as ensemble_ess does.
    expected = float(az.ess(g, method="mean")) * x.var() / g.var()
    assert np.isclose(ensemble_ess(x.reshape(K, -1), 8, "mean"), expected, rtol=1e-12, atol=0)


def test_bulk_ranks_are_the_kept_draws_ranks_of_every_step_exactly():
    # The bulk ESS is the mean ESS of the normal scores of the average ranks of every
    # step among the kept draws: written out here with one binary search per value
    # (ties included: values rounded to 0.05 of a unit sd), it must be the same number
    # to the last bit as ensemble_ess's running counts and quantile lookup.
    rng = np.random.default_rng(3)
    x = np.round(np.swapaxes(_ar1(rng, 30.0, 1.0, (K, 8, 600)), 1, 2), 1)
    for thin in (1, 7):
        kept = np.sort(x[:, ::thin], axis=None)
        ranks = (np.searchsorted(kept, x, "left") + np.searchsorted(kept, x, "right") + 1) / 2
        z = ndtri((ranks - 0.375) / (kept.size + 0.25))
        direct = ensemble_ess(z.reshape(K, -1), 8, "mean", thin=thin)
        assert ensemble_ess(x.reshape(K, -1), 8, "bulk", thin=thin) == direct


def test_bulk_and_tail_from_one_sort_are_ensemble_ess_bulk_and_tail():
    rng = np.random.default_rng(5)
    x = np.round(np.swapaxes(_ar1(rng, 30.0, 1.0, (K, 8, 600)), 1, 2), 2).reshape(K, -1)
    for thin in (1, 7):
        both = ensemble_bulk_tail_ess(x, 8, thin=thin)
        assert both == (
            ensemble_ess(x, 8, "bulk", thin=thin),
            ensemble_ess(x, 8, "tail", thin=thin),
        )
