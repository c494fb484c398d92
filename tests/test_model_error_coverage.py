"""Coverage of mu0 when the data come from the finite-element model, not eq. 10.

Force data simulated from the bonded-punch FE force of the paper's sensor
(tests/data/fe-paper-bonded.csv, precomputed: an FE solve is seconds, the suite
calibrates many data sets) plus Gaussian noise, calibrated with the analytical model
(eq. 10) through the package's LogPosterior and emcee. Over SEEDS data sets, the
fraction of 90% intervals of mu0 that hold the generating mu0:

* without the discrepancy term, and with it under the shipped prior delta_F ~ N(0,
  0.1): the analytical force is 33-54% below the FE force (``model-check``), far more
  than the noise, so the intervals miss;
* with the discrepancy term and a prior informed by ``model-check`` (delta_F = FE /
  eq. 10 - 1 ranges over 0.49-1.20 on 30-150 um: N(0.85, 0.35)).

The coverage table of benchmarks/RESULTS.md and docs/explanation/model-error.md is
this test's output (``pytest -s``).
"""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path

import emcee
import numpy as np
import pytest
from scipy import stats

from bayes_tactile.data.measurements import dataset_from_arrays
from bayes_tactile.inference.likelihood import likelihood_from_mapping
from bayes_tactile.inference.posterior import LogPosterior
from bayes_tactile.inference.priors.files import prior_from_mapping
from bayes_tactile.physics import model, paper
from bayes_tactile.physics.design import PAPER

FE_CURVE = Path(__file__).with_name("data") / "fe-paper-bonded.csv"
SEEDS = 20
MU0 = paper.PARAMETERS["mu0"]
SIGMA_F = 0.05  # N, known to the likelihood
REPEATS = 2


def _fe_curve():
    rows = np.loadtxt(FE_CURVE, delimiter=",", comments="#", skiprows=5)
    return rows[:, 0] * 1e-6, rows[:, 1]


def _prior(delta_sd, delta_mu=0.0):
    text = resources.files("bayes_tactile").joinpath("shipped/priors/weakly-informative.toml")
    document = tomllib.loads(text.read_text())
    document["delta_F"] = {**document["delta_F"], "mu": delta_mu, "sigma": delta_sd}
    # Force data see mu0 = C1 - C2 alone: C2 (and q, gamma, which only the capacitance
    # sees) are held at the paper's values, so C1 carries mu0 and emcee samples two
    # parameters (C1, delta_F) instead of walking the C1-C2 ridge of the prior.
    document["C2"] = {"fixed": paper.VALUES["C2"] / 1e3, "unit": "kPa"}
    document["q"] = {"fixed": paper.Q, "unit": "1"}
    document["gamma"] = {"fixed": paper.GAMMA, "unit": "1"}
    return prior_from_mapping(document, source="weakly-informative, delta_F changed")


def _likelihood(discrepancy):
    table = {
        "observables": ["F"],
        "discrepancy": ["F"] if discrepancy else [],
        "F": {"family": "normal", "noise": "absolute", "sigma": SIGMA_F, "sigma_unit": "N"},
    }
    return likelihood_from_mapping(table, source="coverage test")


def _interval(U, F, prior, likelihood, seed, delta_start):
    lp = LogPosterior(dataset_from_arrays(U, F), PAPER, prior, likelihood)
    # Start on the likelihood's ridge mu0 (1 + delta_F) = s (least squares of eq. 10),
    # spread over delta_F's prior, so the ensemble does not have to find the ridge.
    rng = np.random.default_rng(seed)
    K10 = model.force_per_mu0(U, PAPER)
    s_hat = float(K10 @ F / (K10 @ K10))
    walkers = 16
    delta = rng.normal(*delta_start, size=walkers) if "delta_F" in lp.names else np.zeros(walkers)
    jitter = 1.0 + 1e-3 * rng.normal(size=walkers)
    start = {"C1": jitter * s_hat / (1.0 + delta) + lp.fixed["C2"], "delta_F": delta}
    p0 = lp.to_sampler(lp.pack(start))
    sampler = emcee.EnsembleSampler(
        walkers,
        lp.ndim,
        lp,
        vectorize=True,
        moves=[(emcee.moves.DEMove(), 0.8), (emcee.moves.DESnookerMove(), 0.2)],
    )
    sampler.random_state = np.random.RandomState(seed).get_state()
    sampler.run_mcmc(p0, 1000, progress=False)
    draws = lp.to_natural(sampler.get_chain(discard=400, flat=True))
    mu0 = draws[:, lp.names.index("C1")] - lp.fixed["C2"]
    return np.quantile(mu0, [0.05, 0.95])


def coverage_table():
    """``{variant: (hits, seeds, median interval width / mu0)}``."""
    U1, K = _fe_curve()
    U = np.repeat(U1, REPEATS)
    F_true = MU0 * np.repeat(K, REPEATS)
    variants = {
        "no discrepancy": ((0.0, 0.1), False),
        "delta_F ~ N(0, 0.1) (shipped prior)": ((0.0, 0.1), True),
        "delta_F ~ N(0.85, 0.35) (from model-check)": ((0.85, 0.35), True),
    }
    out = {}
    for name, (delta_prior, discrepancy) in variants.items():
        prior = _prior(delta_prior[1], delta_prior[0])
        likelihood = _likelihood(discrepancy)
        hits, widths = 0, []
        for seed in range(SEEDS):
            F = F_true + SIGMA_F * np.random.default_rng(1000 + seed).normal(size=U.size)
            lo, hi = _interval(U, F, prior, likelihood, seed, delta_prior)
            hits += lo <= MU0 <= hi
            widths.append((hi - lo) / MU0)
        out[name] = (hits, SEEDS, float(np.median(widths)))
    return out


@pytest.mark.slow
def test_coverage_of_mu0_under_fe_data():
    table = coverage_table()
    # The 95% band of the number of hits of a calibrated 90% interval over SEEDS
    # independent data sets: binomial(SEEDS, 0.9) quantiles.
    low, high = stats.binom.ppf([0.025, 0.975], SEEDS, 0.9)
    for name, (hits, n, width) in table.items():
        print(
            f"{name}: {hits}/{n} ({hits / n:.2f}), median width {100 * width:.1f}% of mu0; "
            f"band {low:.0f}-{high:.0f}"
        )
    assert table["no discrepancy"][0] < low
    assert table["delta_F ~ N(0, 0.1) (shipped prior)"][0] < low
    assert low <= table["delta_F ~ N(0.85, 0.35) (from model-check)"][0] <= high
