"""The quantile MCSE of summary.json against the run-to-run spread of the quantiles.

60 independent ensembles (12 walkers each, emcee's stretch move within each block of
walkers, :class:`EnsembleBlocks`, 500 kept steps) on a standard normal: the variance
of each reported quantile (5%, 50%, 95%) across the ensembles over the mean squared
MCSE each reports. With 60 runs the sample variance over the true one is
chi-square(59) / 59, so the ratio lies in [0.62, 1.50] with probability 0.99
(chi2.ppf(0.005, 59) / 59 and chi2.ppf(0.995, 59) / 59) when the MCSE is right; the
mean of 60 squared MCSEs adds a few per cent.
"""

import emcee
import numpy as np
from emcee.moves import StretchMove
from scipy import stats

from bayes_tactile.inference.sampler.moves import EnsembleBlocks
from bayes_tactile.rundir.posterior_file import quantile_diagnostics

RUNS, WALKERS, STEPS, BURN = 60, 12, 500, 100


def _log_density(x):
    return -0.5 * np.sum(x**2, axis=1)


def test_quantile_mcse_matches_spread_over_independent_runs():
    sampler = emcee.EnsembleSampler(
        RUNS * WALKERS,
        1,
        _log_density,
        vectorize=True,
        moves=[(EnsembleBlocks(StretchMove(), RUNS), 1.0)],
    )
    sampler.random_state = np.random.RandomState(4).get_state()
    start = np.random.default_rng(4).standard_normal((RUNS * WALKERS, 1))
    sampler.run_mcmc(start, STEPS + BURN)
    chain = sampler.get_chain()[BURN:, :, 0].reshape(STEPS, RUNS, WALKERS)
    # Every ensemble's draws as one quantity of its own: (1, steps * walkers) each.
    draws = chain.transpose(1, 0, 2).reshape(RUNS, 1, -1)
    quantiles = np.quantile(draws, [0.05, 0.5, 0.95], axis=(1, 2)).T
    d = quantile_diagnostics(draws, WALKERS)
    mcse2 = np.column_stack([d[k]["mcse"] ** 2 for k in ("q05", "q50", "q95")])
    assert all(np.all(d[k]["ess"] > 0) for k in d)
    ratio = np.var(quantiles, axis=0, ddof=1) / np.mean(mcse2, axis=0)
    lo, hi = stats.chi2.ppf([0.005, 0.995], RUNS - 1) / (RUNS - 1)
    assert np.all((lo < ratio) & (ratio < hi)), ratio
