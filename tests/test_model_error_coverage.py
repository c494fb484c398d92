"""Coverage of mu0 when the data come from the finite-element model, not eq. 10.

Force data simulated from the FE force of the paper's sensor, bonded and frictionless
punch (tests/data/fe-paper-<contact>.csv, written by scripts/fe_curves.py: an FE solve
is seconds, the suite calibrates many data sets) plus Gaussian noise, calibrated with
the analytical model (eq. 10) through the package's LogPosterior and emcee. Over SEEDS
data sets, the fraction of 90% intervals of mu0 that hold the generating mu0:

* without the discrepancy term, and with it under the shipped prior delta_F ~ N(0,
  0.1);
* with the discrepancy term and a prior informed by ``model-check``: delta_F = FE /
  eq. 10 - 1 over 30-150 um, its midpoint and half-range (``model_check_prior``: bonded
  0.49-1.20, N(0.84, 0.35); frictionless -0.01-0.26, N(0.12, 0.13)).

The bonded error (33-54% of the FE force) is far beyond the noise: the intervals
without the term, or under the shipped prior, miss. The frictionless error (+1% to
-20%) is smaller; its rows are reported (``pytest -s``) and the model-check-informed
one is checked against the binomial band. The coverage table of benchmarks/RESULTS.md
and docs/explanation/model-error.md is this test's output.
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

DATA = Path(__file__).with_name("data")
SEEDS = 20
MU0 = paper.PARAMETERS["mu0"]
SIGMA_F = 0.05  # N, known to the likelihood
REPEATS = 2
#: emcee steps per data set and the burn-in left out: a two-parameter posterior started
#: on its ridge; every row's hits are within one of those of 1000 steps with 400 left
#: out (benchmarks/RESULTS.md), at half the cost.
STEPS, BURN = 500, 200


def _fe_curve(contact):
    rows = np.loadtxt(DATA / f"fe-paper-{contact}.csv", delimiter=",", skiprows=5)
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
    sampler.run_mcmc(p0, STEPS, progress=False)
    draws = lp.to_natural(sampler.get_chain(discard=BURN, flat=True))
    mu0 = draws[:, lp.names.index("C1")] - lp.fixed["C2"]
    return np.quantile(mu0, [0.05, 0.95])


#: The variants: (delta_F's prior (mu, sigma), or None for the model-check prior;
#: discrepancy term).
VARIANTS = {
    "no discrepancy": ((0.0, 0.1), False),
    "delta_F ~ N(0, 0.1) (shipped prior)": ((0.0, 0.1), True),
    "prior from model-check": (None, True),
}


def model_check_prior(U, K):
    """delta_F's prior from the FE curve: the midpoint and half-range of FE / eq. 10 - 1."""
    delta = K / model.force_per_mu0(U, PAPER) - 1.0
    return 0.5 * (delta.max() + delta.min()), 0.5 * (delta.max() - delta.min())


def coverage_table(contact):
    """``{variant: (hits, seeds, median interval width / mu0)}`` for one contact case."""
    U1, K = _fe_curve(contact)
    U = np.repeat(U1, REPEATS)
    F_true = MU0 * np.repeat(K, REPEATS)
    out = {}
    for name, (delta_prior, discrepancy) in VARIANTS.items():
        if delta_prior is None:
            delta_prior = model_check_prior(U1, K)
            name = f"{name} N({delta_prior[0]:.2f}, {delta_prior[1]:.2f})"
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


def _report(contact, table):
    # The 95% band of the number of hits of a calibrated 90% interval over SEEDS
    # independent data sets: binomial(SEEDS, 0.9) quantiles.
    low, high = stats.binom.ppf([0.025, 0.975], SEEDS, 0.9)
    for name, (hits, n, width) in table.items():
        print(
            f"{contact}, {name}: {hits}/{n} ({hits / n:.2f}), median width "
            f"{100 * width:.1f}% of mu0; band {low:.0f}-{high:.0f}"
        )
    return low, high


def _model_check_row(table):
    (row,) = (v for k, v in table.items() if k.startswith("prior from model-check"))
    return row


@pytest.mark.slow
def test_coverage_of_mu0_under_bonded_fe_data():
    table = coverage_table("bonded")
    low, high = _report("bonded", table)
    assert table["no discrepancy"][0] < low
    assert table["delta_F ~ N(0, 0.1) (shipped prior)"][0] < low
    assert low <= _model_check_row(table)[0] <= high


@pytest.mark.slow
def test_coverage_of_mu0_under_frictionless_fe_data():
    table = coverage_table("frictionless")
    low, high = _report("frictionless", table)
    # Eq. 10 is up to 20% from this FE force, far more than the noise (0.05 N on
    # 0.9-4.9 N): without the term the intervals (about 2% of mu0 wide) miss.
    assert table["no discrepancy"][0] < low
    assert low <= _model_check_row(table)[0] <= high
