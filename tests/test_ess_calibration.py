"""The reported Monte Carlo standard error is right about the spread of posterior means.

Independent short runs of the package's own sampler driver on a target with a known
answer (a standard normal in D = 6 dimensions, posterior mean 0): the root mean
square of the runs' posterior means about 0 must match the mean reported MCSE.

If the MCSE is right, each coordinate's mean over a run is ~ N(0, MCSE^2), so
``sum (mean / sigma)^2`` over R runs and D coordinates is chi-square with R D degrees
of freedom (the coordinates' errors are uncorrelated by the target's symmetry, the
sampler being affine invariant). The ratio ``sqrt(mean(mean^2)) / mean(MCSE)``
therefore lies in ``[sqrt(chi2_{0.005}(RD) / RD), sqrt(chi2_{0.995}(RD) / RD)]``
(99%): [0.883, 1.118] for R = 40, D = 6. Run with the default adaptive moves and with
the de-snooker moves. With de-snooker, ArviZ's ESS on the stored layout (each
ensemble one chain, walkers interleaved: what summary.json reported before 0.4.0)
gives 1.24 on these seeds, outside the band (100 runs: 1.22; 0.3.0's estimate on the
kept steps, 1.05), which shows the test can see a wrong estimate.

The same runs check the quantile MCSE of summary.json (the 5%, 50% and 95% quantiles,
known here: -1.645, 0, 1.645): ``sum ((q - truth) / MCSE)^2`` over the R D estimates of
each quantile is again chi-square with R D degrees of freedom, so its mean lies in
``[chi2_{0.005}(RD) / RD, chi2_{0.995}(RD) / RD]`` = [0.781, 1.251] (99%). ArviZ's
quantile MCSE alone, each walker a chain (its ESS counts the walkers of an ensemble as
independent), gives 1.26 and 1.29 for the 5% quantile and the median with the adaptive
moves on these seeds, outside the band.
"""

from __future__ import annotations

import arviz as az
import numpy as np
import pytest
from scipy import stats

from bayes_tactile.inference.convergence import ensemble_mcse
from bayes_tactile.inference.sampler import run_ensembles
from bayes_tactile.inference.sampler.settings import SamplerSettings
from bayes_tactile.io.inference_data import quantile_ess_mcse
from bayes_tactile.rundir.posterior_file import QUANTILES, quantile_diagnostics

RUNS, DIM, ENSEMBLES, WALKERS = 40, 6, 2, 16


def _log_density(x: np.ndarray) -> np.ndarray:
    return -0.5 * np.sum(np.atleast_2d(x) ** 2, axis=1)


def _prior(rng: np.random.Generator, n: int) -> np.ndarray:
    return rng.normal(0.0, 3.0, (n, DIM))


@pytest.mark.slow
@pytest.mark.parametrize("moves", ["adaptive", "de-snooker"])
def test_reported_mcse_matches_the_spread_of_independent_runs(moves):
    means, new, old = [], [], []
    z_new, z_old = [], []  # (runs, quantiles, DIM): quantile errors in reported MCSEs
    truth = stats.norm.ppf(QUANTILES)[:, None]
    for r in range(RUNS):
        settings = SamplerSettings(
            ensembles=ENSEMBLES,
            walkers=WALKERS,
            chunk=100,
            check_every=100,
            max_steps=20_000,
            seed=7000 + r,
            moves=moves,
            progress=False,
        )
        result = run_ensembles(_log_density, tuple(f"x{i}" for i in range(DIM)), _prior, settings)
        assert result.converged
        burn, thin = result.burn_and_thin()
        # Every post-burn-in step, (ensembles, steps * walkers), step-major; posterior.nc
        # keeps every thin-th step of these.
        full = np.stack([c.chain[burn:].reshape(-1, DIM) for c in result.chains])
        draws = np.stack([c.chain[burn::thin].reshape(-1, DIM) for c in result.chains])
        means.append(draws.mean(axis=(0, 1)))
        new.append([ensemble_mcse(full[..., j], WALKERS, thin=thin) for j in range(DIM)])
        old.append([float(az.mcse(draws[..., j], method="mean")) for j in range(DIM)])
        error = np.quantile(draws, QUANTILES, axis=(0, 1)) - truth
        steps = np.moveaxis(full, -1, 0)  # (DIM, ensembles, steps * walkers)
        d = quantile_diagnostics(steps, WALKERS, thin=thin)
        z_new.append(error / np.array([d[f"q{round(100 * p):02d}"]["mcse"] for p in QUANTILES]))
        # Each walker's kept steps one chain: (ensembles * walkers, kept steps, DIM).
        chains = draws.reshape(ENSEMBLES, -1, WALKERS, DIM).transpose(0, 2, 1, 3)
        walker_chains = quantile_ess_mcse(chains.reshape(ENSEMBLES * WALKERS, -1, DIM), QUANTILES)
        z_old.append(error / np.array([m for _, m in walker_chains]))
    means, new, old = np.array(means), np.array(new), np.array(old)
    n = RUNS * DIM
    lo, hi = np.sqrt(stats.chi2.ppf([0.005, 0.995], n) / n)
    observed_sq = np.mean(means**2, axis=0)  # the known answer is 0

    def ratio(mcse: np.ndarray) -> float:
        return float(np.sqrt(np.mean(observed_sq / mcse.mean(axis=0) ** 2)))

    assert lo <= ratio(new) <= hi, (ratio(new), lo, hi)
    q_lo, q_hi = stats.chi2.ppf([0.005, 0.995], n) / n
    q_new = np.mean(np.array(z_new) ** 2, axis=(0, 2))
    assert np.all((q_lo <= q_new) & (q_new <= q_hi)), (q_new, q_lo, q_hi)
    if moves == "adaptive":
        # The walkers of an ensemble counted as independent chains: too small an MCSE.
        assert np.mean(np.array(z_old) ** 2, axis=(0, 2))[1] > q_hi
    if moves == "de-snooker":
        # The test has the power to see a wrong estimate: the estimator this replaces
        # is too optimistic by more than chance allows with these moves, whose draws
        # correlate more (with the adaptive moves' nearly independent draws on this
        # Gaussian target, ArviZ's estimate on the stored layout is within the band).
        assert ratio(old) > hi, (ratio(old), hi)
