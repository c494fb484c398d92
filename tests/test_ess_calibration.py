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
"""

from __future__ import annotations

import arviz as az
import numpy as np
import pytest
from scipy import stats

from bayes_tactile.inference.convergence import ensemble_mcse
from bayes_tactile.inference.sampler import run_ensembles
from bayes_tactile.inference.sampler.settings import SamplerSettings

RUNS, DIM, ENSEMBLES, WALKERS = 40, 6, 2, 16


def _log_density(x: np.ndarray) -> np.ndarray:
    return -0.5 * np.sum(np.atleast_2d(x) ** 2, axis=1)


def _prior(rng: np.random.Generator, n: int) -> np.ndarray:
    return rng.normal(0.0, 3.0, (n, DIM))


@pytest.mark.slow
@pytest.mark.parametrize("moves", ["adaptive", "de-snooker"])
def test_reported_mcse_matches_the_spread_of_independent_runs(moves):
    means, new, old = [], [], []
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
    means, new, old = np.array(means), np.array(new), np.array(old)
    n = RUNS * DIM
    lo, hi = np.sqrt(stats.chi2.ppf([0.005, 0.995], n) / n)
    observed_sq = np.mean(means**2, axis=0)  # the known answer is 0

    def ratio(mcse: np.ndarray) -> float:
        return float(np.sqrt(np.mean(observed_sq / mcse.mean(axis=0) ** 2)))

    assert lo <= ratio(new) <= hi, (ratio(new), lo, hi)
    if moves == "de-snooker":
        # The test has the power to see a wrong estimate: the estimator this replaces
        # is too optimistic by more than chance allows with these moves, whose draws
        # correlate more (with the adaptive moves' nearly independent draws on this
        # Gaussian target, ArviZ's estimate on the stored layout is within the band).
        assert ratio(old) > hi, (ratio(old), hi)
