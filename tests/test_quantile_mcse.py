"""The quantile MCSE of summary.json against the run-to-run spread of the quantiles.

30 independent emcee ensembles (12 walkers, stretch move, 500 kept steps) on a
standard normal: the variance of each reported quantile (5%, 50%, 95%) across the
runs over the mean squared MCSE the run reports. With 30 runs the sample variance
over the true one is chi-square(29) / 29, so the ratio lies in [0.46, 1.81] with
probability 0.99 (chi2.ppf(0.005, 29) / 29 and chi2.ppf(0.995, 29) / 29) when the
MCSE is right; the mean of 30 squared MCSEs adds a few per cent.
"""

import emcee
import numpy as np
from scipy import stats

from bayes_tactile.rundir.posterior_file import quantile_diagnostics

RUNS, WALKERS, STEPS, BURN = 30, 12, 500, 100


def _log_density(x):
    return -0.5 * np.sum(x**2, axis=1)


def test_quantile_mcse_matches_spread_over_independent_runs():
    quantiles, mcse2 = [], []
    for r in range(RUNS):
        sampler = emcee.EnsembleSampler(WALKERS, 1, _log_density, vectorize=True)
        sampler.random_state = np.random.RandomState(r).get_state()
        start = np.random.default_rng(r).standard_normal((WALKERS, 1))
        sampler.run_mcmc(start, STEPS + BURN)
        draws = sampler.get_chain()[BURN:, :, 0].reshape(1, -1)  # step-major, 1 ensemble
        quantiles.append(np.quantile(draws, [0.05, 0.5, 0.95]))
        d = quantile_diagnostics(draws, WALKERS)
        mcse2.append([d[k]["mcse"] ** 2 for k in ("q05", "q50", "q95")])
        assert all(d[k]["ess"] > 0 for k in d)
    ratio = np.var(quantiles, axis=0, ddof=1) / np.mean(mcse2, axis=0)
    lo, hi = stats.chi2.ppf([0.005, 0.995], RUNS - 1) / (RUNS - 1)
    assert np.all((lo < ratio) & (ratio < hi)), ratio
