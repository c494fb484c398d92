"""Bayesian calibration: exact posteriors, prior recovery, recovery, the ridge, robustness, resume.

Tolerances are Monte-Carlo errors from the effective sample size (ESS) reported by
the run itself: the sd of a posterior-mean estimate is sd / sqrt(ESS); of a
posterior-sd estimate about sd / sqrt(2 ESS); of a p-quantile
sqrt(p (1 - p) / ESS) / density. Each check allows 4 such sd.
"""

from __future__ import annotations

import json

import arviz as az
import h5py
import numpy as np
import pytest
from scipy import stats

from bayes_tactile.data.csv_reader import load_dataset
from bayes_tactile.inference.priors.files import load_prior
from bayes_tactile.physics import model
from bayes_tactile.physics.design import PAPER
from bayes_tactile.workflows.run import ResultExistsError, run

from .calib_helpers import FIXED_C2_Q_GAMMA, write_csv, write_prior, write_run

TABLE1 = load_dataset("paper-table1")


def posterior(outcome):
    return az.from_netcdf(outcome.directory / "posterior.nc")


def test_force_only_posterior_is_the_closed_form_gaussian(tmp_path):
    """sigma_F fixed and a flat prior on mu0: the posterior of mu0 is N(m, s^2) exactly.

    F = mu0 K(U) is linear in mu0, so with C2 fixed and C1 uniform over a box far
    wider than the likelihood, m = sum(K F) / sum(K^2) and s = sigma / sqrt(sum K^2).
    """
    prior = write_prior(
        tmp_path,
        "flat-mu0",
        """
        [C1]
        distribution = "uniform"
        lower = -500.0
        upper = 1500.0
        unit = "kPa"
"""
        + FIXED_C2_Q_GAMMA
        + """
        """,
    )
    sigma = 0.3
    cfg = write_run(
        tmp_path,
        prior=str(prior),
        likelihood={
            "observables": ["F"],
            "F": {"family": "normal", "sigma": sigma, "sigma_unit": "N"},
        },
        sampler={"walkers": 8},
    )
    outcome = run(cfg)
    assert outcome.summary["converged"]
    K = model.force_per_mu0(TABLE1.U, PAPER)
    m = float(K @ TABLE1.F / (K @ K))
    s = sigma / float(np.sqrt(K @ K))
    mu0 = outcome.summary["parameters"]["mu0"]
    ess = mu0["ess_bulk"]
    assert abs(mu0["mean"] - m) < 4 * s / np.sqrt(ess)
    assert abs(mu0["sd"] / s - 1) < 4 / np.sqrt(2 * ess)


def test_capacitance_posterior_matches_grid_quadrature(tmp_path):
    """sigma_dC fixed, flat priors on q and gamma: marginal quantiles equal a 2-D grid's."""
    prior = write_prior(
        tmp_path,
        "flat-q-gamma",
        """
        [C1]
        fixed = 140.5
        unit = "kPa"
        [C2]
        fixed = -79.06
        unit = "kPa"
        [q]
        distribution = "uniform"
        lower = 0.0
        upper = 2.0
        unit = "1"
        [gamma]
        distribution = "uniform"
        lower = -3.0
        upper = 3.0
        unit = "1"
        """,
    )
    sigma = 0.1e-15
    cfg = write_run(
        tmp_path,
        prior=str(prior),
        likelihood={
            "observables": ["dC"],
            "dC": {"family": "normal", "sigma": 0.1, "sigma_unit": "fF"},
        },
        sampler={"walkers": 16},
    )
    outcome = run(cfg)
    assert outcome.summary["converged"]

    plate, log_ratio = model.capacitance_basis(TABLE1.U, PAPER)
    q = np.linspace(0.05, 0.6, 1101)
    g = np.linspace(-0.9, 0.4, 1301)
    Q, G = np.meshgrid(q, g, indexing="ij")
    pred = Q[..., None] * PAPER.eps_r * plate * np.exp(G[..., None] * log_ratio)
    loglik = -0.5 * np.sum(((TABLE1.dC - pred) / sigma) ** 2, axis=-1)
    w = np.exp(loglik - loglik.max())
    # The grid covers the posterior: its edges carry negligible mass.
    assert (
        w[0].max() < 1e-8 and w[-1].max() < 1e-8 and w[:, 0].max() < 1e-8 and w[:, -1].max() < 1e-8
    )
    post = posterior(outcome).posterior
    for name, axis_values, marginal in (
        ("q", q, w.sum(axis=1)),
        ("gamma", g, w.sum(axis=0)),
    ):
        cdf = np.cumsum(marginal) / marginal.sum()
        density = marginal / marginal.sum() / np.diff(axis_values)[0]
        draws = post[name].values.ravel()
        ess = outcome.summary["parameters"][name]["ess_bulk"]
        step = np.diff(axis_values)[0]
        for p in (0.05, 0.5, 0.95):
            x_grid = np.interp(p, cdf, axis_values)
            f = np.interp(x_grid, axis_values, density)
            mc_sd = np.sqrt(p * (1 - p) / ess) / f
            # 4 MC sd plus the grid's resolution (one cell).
            assert abs(np.quantile(draws, p) - x_grid) < 4 * mc_sd + step, (name, p)


SHIPPED = ["weakly-informative", "pdms-literature", "paper-fe"]


def test_prior_recovery_with_likelihood_off(tmp_path):
    """With the likelihood switched off the sampler returns each shipped prior.

    Draws are thinned by tau, so they are near-independent; each parameter's draws are
    compared with an independent sample from the prior (two-sample KS, on at most
    ESS draws), then the p-values of all parameters of all files are tested for
    uniformity.
    """
    p_values = []
    rng = np.random.default_rng(11)
    for name in SHIPPED:
        cfg = write_run(
            tmp_path,
            name=f"prior-{name}",
            prior=name,
            likelihood={"observables": [], "prior_only": True},
        )
        outcome = run(cfg)
        assert outcome.summary["converged"], name
        post = posterior(outcome).posterior
        prior = load_prior(name)
        reference = prior.sample(rng, 20_000)
        for param in ("C1", "C2", "q", "gamma"):
            if param not in outcome.summary["sampled"]:
                continue
            draws = post[param].values.ravel()
            ess = int(min(outcome.summary["parameters"][param]["ess_bulk"], draws.size))
            subset = rng.choice(draws, size=ess, replace=False)
            p_values.append(stats.ks_2samp(subset, reference[param]).pvalue)
    assert len(p_values) >= 12
    # Uniformity of the p-values (KS against U(0, 1)) at the 1% level.
    assert stats.kstest(p_values, "uniform").pvalue > 0.01
    assert min(p_values) > 0.001 / len(p_values)  # Bonferroni at 0.1%


def test_recovers_known_parameters_from_synthetic_data(tmp_path):
    truth = {"mu0": 250e3, "q": 0.3, "gamma": -0.2, "sigma_F": 0.05, "sigma_dC": 0.05e-15}
    U = np.linspace(20e-6, 300e-6, 12)
    rng = np.random.default_rng(5)
    F = model.contact_force(U, truth["mu0"], PAPER) + rng.normal(0, truth["sigma_F"], U.size)
    dC = model.capacitance_change(U, truth["q"], truth["gamma"], PAPER) + rng.normal(
        0, truth["sigma_dC"], U.size
    )
    data = write_csv(tmp_path, "synthetic", U * 1e6, F, dC * 1e15)
    cfg = write_run(
        tmp_path,
        dataset=str(data),
        likelihood={"F": {"family": "normal"}, "dC": {"family": "normal"}},
    )
    outcome = run(cfg)
    params = outcome.summary["parameters"]
    assert outcome.summary["converged"]
    for name, value in truth.items():
        p = params[name]
        # The truth lies within the central 99.8% of a calibrated posterior
        # (a 3-sd Gaussian equivalent); a 90% interval would fail 1 in 10 runs.
        lo, hi = p["mean"] - 3.1 * p["sd"], p["mean"] + 3.1 * p["sd"]
        assert lo < value < hi, (name, p, value)


def test_ridge_C1_minus_C2_narrow_C1_plus_C2_follows_prior(tmp_path):
    cfg = write_run(tmp_path)
    outcome = run(cfg)
    ident = outcome.summary["identifiability"]
    assert ident["C1_minus_C2"]["contraction"] > 0.99
    # Under the weakly-informative prior C1 and C2 are iid, so C1 + C2 is independent
    # of C1 - C2 a priori and the data cannot move it. Its variance ratio has a
    # Monte-Carlo error of about sqrt(2 / ESS) + sqrt(2 / prior draws); 4 sd.
    ess = min(outcome.summary["parameters"][n]["ess_bulk"] for n in ("C1", "C2"))
    tolerance = 4 * (np.sqrt(2 / ess) + np.sqrt(2 / 4000))
    assert abs(ident["C1_plus_C2"]["contraction"]) < tolerance
    assert "C1 and C2 one by one are known only through the prior" in ident["statement"]


FORCE_ONLY_PRIOR = """
[C1]
distribution = "normal"
mu = 0.0
sigma = 1000.0
unit = "kPa"
[C2]
distribution = "normal"
mu = 0.0
sigma = 1000.0
unit = "kPa"
[q]
fixed = 0.25
unit = "1"
[gamma]
fixed = -0.27
unit = "1"
[sigma_F]
distribution = "halfnormal"
sigma = 0.5
unit = "N"
"""


def _mu0_median(tmp_path, name, family, drop_90):
    """mu0 from the force data alone (q and gamma fixed: the force does not see them)."""
    U, F, dC = TABLE1.U, TABLE1.F, TABLE1.dC
    keep = np.ones(U.size, bool)
    if drop_90:
        keep[2] = False
    data = write_csv(tmp_path, f"table1-{name}", U[keep] * 1e6, F[keep], dC[keep] * 1e15)
    lik = {"observables": ["F"], "F": {"family": family}}
    if family == "student_t":
        lik["F"]["nu"] = 4
    prior = write_prior(tmp_path, "force-only", FORCE_ONLY_PRIOR)
    cfg = write_run(
        tmp_path,
        name=name,
        dataset=str(data),
        prior=str(prior),
        likelihood=lik,
        sampler={"walkers": 8},
    )
    outcome = run(cfg)
    assert outcome.summary["converged"], name
    return outcome.summary["parameters"]["mu0"]


def test_student_t_is_more_robust_to_the_90um_force(tmp_path):
    shifts = {}
    for family in ("normal", "student_t"):
        all5 = _mu0_median(tmp_path, f"{family}-all", family, False)
        four = _mu0_median(tmp_path, f"{family}-four", family, True)
        shifts[family] = abs(all5["q50"] - four["q50"])
        # Monte-Carlo sd of each median: about 1.25 sd / sqrt(ESS).
        mc = 1.25 * np.hypot(
            all5["sd"] / np.sqrt(all5["ess_bulk"]), four["sd"] / np.sqrt(four["ess_bulk"])
        )
        shifts[family + "_mc"] = mc
    # The difference of the shifts exceeds 4 Monte-Carlo sd of the two shifts combined.
    assert shifts["normal"] - shifts["student_t"] > 4 * np.hypot(
        shifts["normal_mc"], shifts["student_t_mc"]
    )


def test_resumed_run_equals_uninterrupted_run_step_for_step(tmp_path):
    # The cap well above the steps this seed converges in (its proposal's Pareto k puts
    # phase 2 in the mixed moves): both runs decide by the rule.
    sampler = {"chunk": 200, "check_every": 100, "max_steps": 4800, "walkers": 16}
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    whole = run(write_run(tmp_path / "a", sampler=sampler))
    cfg_b = write_run(tmp_path / "b", sampler=sampler)
    first = run(cfg_b, stop_after_chunks=2)
    assert first.status == "interrupted" and first.summary is None
    resumed = run(cfg_b)
    assert resumed.sampling.resumed_from == 400
    # Both reach the convergence rule's decision (the ESS of the kept draws included),
    # the resumed one after replaying the checks of the steps it resumed from.
    assert whole.status == resumed.status == "converged"
    with (
        h5py.File(whole.directory / "chain.h5") as fa,
        h5py.File(resumed.directory / "chain.h5") as fb,
    ):
        for k in range(4):
            a, b = fa[f"ensemble_{k}"], fb[f"ensemble_{k}"]
            n = a.attrs["iteration"]
            assert n == b.attrs["iteration"]
            np.testing.assert_array_equal(a["chain"][:n], b["chain"][:n])
            np.testing.assert_array_equal(a["log_prob"][:n], b["log_prob"][:n])
            np.testing.assert_array_equal(a["accepted"][:], b["accepted"][:])
    sa = json.loads((whole.directory / "summary.json").read_text())
    sb = json.loads((resumed.directory / "summary.json").read_text())
    assert sa["parameters"] == sb["parameters"]


def test_same_seed_same_chain_and_finished_run_is_kept(tmp_path):
    sampler = {"max_steps": 600, "chunk": 300}
    cfg = write_run(tmp_path, sampler=sampler)
    first = run(cfg, out=tmp_path / "one")
    second = run(cfg, out=tmp_path / "two")
    assert first.summary["parameters"] == second.summary["parameters"]
    with pytest.raises(ResultExistsError, match="--force"):
        run(cfg, out=tmp_path / "one")
    again = run(cfg, out=tmp_path / "one", force=True)
    assert any("moved the previous result" in m for m in again.messages)
    assert list((tmp_path / "one").glob("replaced-*/summary.json"))
