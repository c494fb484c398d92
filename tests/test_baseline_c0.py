"""Each test's baseline C0 of an absolute-C file: a parameter, integrated out exactly.

The zero-displacement readings are observations of C0 (inference/noise.py,
BaselineDensity); the likelihood of the other parameters is the Gaussian integral
over C0 (and a drift), checked here against numerical quadrature, and the 90%
intervals of mu0, q, gamma and sigma_dC cover their generating values over data
sets made outside the inference code (tests/baseline_helpers.py).
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from scipy import integrate, stats

from bayes_tactile.cli.app import main
from bayes_tactile.data.csv_reader import load_dataset
from bayes_tactile.inference.likelihood import LikelihoodError, likelihood_from_mapping
from bayes_tactile.inference.noise import BaselineConfig
from bayes_tactile.inference.posterior import LogPosterior
from bayes_tactile.inference.priors.files import load_prior
from bayes_tactile.rundir import load_run

from .baseline_helpers import CHECKED, DESIGN, ROOT, TRUTH, absolute_c_csv, interval_hits
from .calib_helpers import write_run

SENSOR = (ROOT / "sensors" / "example-50um.toml").as_posix()

GAUSSIAN = {"F": {"family": "normal"}, "dC": {"family": "normal"}}
THETA = {
    "C1": 150e3,
    "C2": -60e3,
    "q": 0.3,
    "gamma": -0.15,
    "sigma_F": 0.03,
    "sigma_dC": 0.025e-15,
}


def _posterior(path, baseline: BaselineConfig) -> LogPosterior:
    likelihood = dataclasses.replace(
        likelihood_from_mapping(GAUSSIAN, source="test"), baseline=baseline
    )
    return LogPosterior(load_dataset(path), DESIGN, load_prior("weakly-informative"), likelihood)


@pytest.mark.parametrize(
    "baseline",
    [
        BaselineConfig(),
        BaselineConfig(zero_noise=0.25e-15),
        BaselineConfig(prior_sd=0.04e-15),
        BaselineConfig(drift=True),
        BaselineConfig(drift=True, zero_noise=0.1e-15, prior_sd=0.05e-15),
    ],
    ids=["same-noise", "stated-zero-noise", "gaussian-prior", "drift", "drift-all"],
)
def test_the_likelihood_is_the_integral_over_each_tests_baseline(tmp_path, baseline):
    path = tmp_path / "data.csv"
    path.write_text(absolute_c_csv(np.random.default_rng(5), 0.02e-15))
    posterior = _posterior(path, baseline)
    dataset = posterior.dataset
    theta = posterior.pack({k: [v] for k, v in THETA.items()})
    model = posterior.predictions({k: np.array([[v]]) for k, v in THETA.items()})
    sigma = THETA["sigma_dC"]
    sigma_z = baseline.zero_noise or sigma
    # The joint density of the readings given C0 (and a drift), by scipy's normal, and
    # its integral by quadrature: what the closed form must equal.
    expected = stats.norm.logpdf(dataset.F, model["F"][0], THETA["sigma_F"]).sum()
    for t in sorted(dataset.zero_readings):
        mine = dataset.test == t
        C = dataset.dC[mine] + dataset.baseline[t]
        f = model["dC"][0][mine]
        zeros = dataset.zero_readings[t]
        first = dataset.zero_order[t].min()
        s, s_zero = dataset.order[mine] - first, dataset.zero_order[t] - first
        c_hat = zeros.mean()

        def log_joint(c0, drift, C=C, f=f, zeros=zeros, s=s, s_zero=s_zero, c_hat=c_hat):
            # c0, drift: arrays of grid points (...,); the density of every reading at each.
            c0, drift = c0[..., None], drift[..., None]
            value = stats.norm.logpdf(C, c0 + drift * s + f, sigma).sum(-1)
            value += stats.norm.logpdf(zeros, c0 + drift * s_zero, sigma_z).sum(-1)
            if baseline.prior_sd is not None:
                value += stats.norm.logpdf(c0[..., 0], c_hat, baseline.prior_sd)
            return value

        # The integral by the trapezoid rule on a grid of +-12 sd about the joint's peak,
        # in coordinates whitened by its least-squares covariance (a Gaussian integrand:
        # the rule's error is below 1e-12 at this spacing).
        cols = 2 if baseline.drift else 1
        a = np.column_stack([np.ones(C.size + zeros.size), np.concatenate([s, s_zero])])[:, :cols]
        w = np.concatenate([np.full(C.size, sigma**-2), np.full(zeros.size, sigma_z**-2)])
        A = (a * w[:, None]).T @ a
        if baseline.prior_sd is not None:
            A[0, 0] += baseline.prior_sd**-2
        rhs = (a * w[:, None]).T @ np.concatenate([C - f, zeros])
        if baseline.prior_sd is not None:
            rhs[0] += c_hat / baseline.prior_sd**2
        peak = np.linalg.solve(A, rhs)
        L = np.linalg.cholesky(np.linalg.inv(A))
        grid = np.linspace(-12, 12, 121)
        points = np.stack(np.meshgrid(*[grid] * cols, indexing="ij"), -1)  # (..., cols)
        x = peak + points @ L.T
        drift = x[..., 1] if cols == 2 else np.zeros(x.shape[:-1])
        values = log_joint(x[..., 0], drift)
        ref = values.max()
        value = np.exp(values - ref)
        for _ in range(cols):
            value = integrate.trapezoid(value, grid, axis=0)
        value *= np.linalg.det(L)
        expected += ref + np.log(value)
    got = posterior.log_likelihood(theta)[0]
    # The trapezoid rule's relative error on a Gaussian (< 1e-12): log error ~1e-12; the
    # sum of ~60 log densities of magnitude ~35 rounds at ~1e-12.
    assert got == pytest.approx(expected, abs=1e-8)
    # The sampler's path (the log-posterior) holds the same likelihood.
    u = posterior.to_sampler(theta)
    jacobian = u[0][posterior.log_scale].sum()
    assert posterior(u)[0] == pytest.approx(
        posterior.log_prior(theta)[0] + got + jacobian, abs=1e-9
    )


def test_the_conditional_baseline_is_the_gaussian_of_the_zero_readings_and_the_points(tmp_path):
    # One test, no drift: C0 | rest is Gaussian with precision n/s^2 + k/s_z^2 and mean
    # the precision-weighted mean of (C - f) and the zero readings.
    path = tmp_path / "data.csv"
    path.write_text(absolute_c_csv(np.random.default_rng(9), 0.02e-15))
    posterior = _posterior(path, BaselineConfig(zero_noise=0.2e-15))
    dataset = posterior.dataset
    theta = posterior.pack({k: [v, v] for k, v in THETA.items()})
    model = posterior.predictions({k: np.array([[v]]) for k, v in THETA.items()})["dC"][0]
    beta, offsets = posterior.baseline_draws(theta, np.random.default_rng(0))
    assert beta.shape == (2, 3, 1) and offsets.shape == (2, dataset.n)
    mean, cov = posterior.baseline.conditional(model[None, :], THETA["sigma_dC"])
    for j, t in enumerate(sorted(dataset.zero_readings)):
        mine = dataset.test == t
        w, wz = THETA["sigma_dC"] ** -2, 0.2e-15**-2
        r = dataset.dC[mine] - model[mine]
        z = dataset.zero_readings[t] - dataset.baseline[t]
        precision = w * r.size + wz * z.size
        assert mean[0, j, 0] == pytest.approx((w * r.sum() + wz * z.sum()) / precision, rel=1e-12)
        assert cov[0, j, 0, 0] == pytest.approx(1 / precision, rel=1e-12)


def test_an_absolute_c_file_needs_a_gaussian_absolute_capacitance_noise(tmp_path):
    path = tmp_path / "data.csv"
    path.write_text(absolute_c_csv(np.random.default_rng(1), 0.02e-15))
    likelihood = likelihood_from_mapping(
        {"F": {"family": "normal"}, "dC": {"family": "student_t"}}, source="run.toml"
    )
    with pytest.raises(LikelihoodError, match="likelihood.dC needs family = 'normal'"):
        LogPosterior(load_dataset(path), DESIGN, load_prior("weakly-informative"), likelihood)


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ({"drift": "yes"}, "likelihood.baseline.drift = 'yes': must be true or false"),
        ({"zero_noise": 0.3}, "likelihood.baseline.zero_noise_unit = None"),
        ({"zero_noise": -1, "zero_noise_unit": "fF"}, "must be positive and finite"),
        ({"prior_sd": "wide"}, "likelihood.baseline.prior_sd = 'wide'; allowed: 'flat'"),
        ({"offset": 1}, r"unknown key\(s\) \['offset'\] in \[likelihood.baseline\]"),
    ],
)
def test_a_bad_baseline_table_is_refused_naming_the_key(table, message):
    with pytest.raises(LikelihoodError, match=message):
        likelihood_from_mapping({"baseline": table}, source="run.toml")


def test_the_baseline_table_reads_units():
    config = likelihood_from_mapping(
        {
            "baseline": {
                "zero_noise": 0.3,
                "zero_noise_unit": "fF",
                "drift": True,
                "prior_sd": 2,
                "prior_unit": "fF",
            }
        },
        source="run.toml",
    ).baseline
    assert config == BaselineConfig(zero_noise=0.3e-15, drift=True, prior_sd=2e-15)


def test_a_run_writes_each_tests_c0_draws_and_says_how_the_baseline_is_treated(tmp_path, capsys):
    path = tmp_path / "data.csv"
    path.write_text(absolute_c_csv(np.random.default_rng(3), 0.02e-15))
    run_file = write_run(
        tmp_path,
        dataset=str(path),
        likelihood={"F": {"family": "normal"}, "dC": {"family": "normal"}},
        sampler={"ensembles": 2},
    )
    # The data's sensor (example-50um), stated in the run file.
    text = run_file.read_text().replace("[data]", f'[sensor]\nfile = "{SENSOR}"\n[data]', 1)
    run_file.write_text(text)
    assert main(["run", str(run_file), "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert "baseline     C0 of each test a parameter (a flat prior)" in err
    run_dir = run_file.parent / "test-run"
    summary = json.loads((run_dir / "summary.json").read_text(encoding="utf-8"))
    assert set(summary["baseline"]["zero_readings"]) == {"1", "2", "3"}
    run = load_run(run_dir)
    C0 = run.draws(["C0"])["C0"]
    assert C0.shape[1] == 3
    assert run.posterior_file.posterior["C0"].attrs["units"] == "pF"
    for j, t in enumerate((1, 2, 3)):
        entry = summary["parameters"][f"C0[{t}]"]
        assert entry["q50"] == pytest.approx(np.median(C0[:, j]))
        # The two zero readings of 0.02 fF and the 20 points: C0 known to ~0.01 fF.
        zeros = run.dataset.zero_readings[t]
        assert abs(entry["q50"] - zeros.mean()) < 5 * 0.02e-15


@pytest.mark.slow
@pytest.mark.parametrize("factor", [1, 10], ids=["zero-noise-equal", "zero-noise-10x"])
def test_90_percent_intervals_cover_the_generating_values(tmp_path, factor):
    """40 data sets of absolute C (3 tests x 2 cycles, 0-150 um), made outside the code.

    The zero readings have the capacitance noise (factor 1) or ten times it, stated in
    the run (factor 10). Band: each count of 40 is Binomial(40, 0.9) if the intervals
    are calibrated; 4 parameters x 2 noise levels are 8 counts, so each is checked at
    0.01 / 8: P(count <= 28) = 0.00038 < 0.00125 <= P(count <= 29), the count must be
    at least 29 (an upper limit cannot be tested: P(40 of 40) = 0.015). Subtracting
    the zero reading as exact instead (``interval_hits(..., subtract=True)``) gives
    q 19, gamma 28 and sigma_dC 23 of 40 (factor 1) and q 13, gamma 22 and
    sigma_dC 0 of 40 (factor 10) on these data sets.
    """
    counts = dict.fromkeys(CHECKED, 0)
    for i in range(40):
        rng = np.random.default_rng([2026, factor, i])
        path = tmp_path / f"data{i}.csv"
        path.write_text(absolute_c_csv(rng, factor * TRUTH["sigma_dC"]))
        result = interval_hits(path, factor * TRUTH["sigma_dC"], seed=100 + i)
        assert result["converged"], i
        for name, hit in result["hits"].items():
            counts[name] += hit
    assert all(count >= 29 for count in counts.values()), counts


def test_an_sbc_of_an_absolute_c_run_simulates_absolute_c_in_the_runs_layout(tmp_path):
    from bayes_tactile.workflows.sbc.config import load_sbc_config
    from bayes_tactile.workflows.sbc.simulate import plan_replicates

    cfg = load_sbc_config(ROOT / "runs" / "sbc-absolute-c.toml", out=tmp_path / "out")
    assert cfg.layout is not None and cfg.layout.capacitance == "C"
    cfg = dataclasses.replace(cfg, replicates=2)
    for replicate in plan_replicates(cfg):
        data = dict(replicate.member.files)["data.csv"]
        path = tmp_path / f"rep{replicate.index}.csv"
        path.write_bytes(data)
        simulated = load_dataset(path)
        # The example's layout: 2 tests, a zero reading at the start of each of 2 cycles.
        assert simulated.capacitance == "C" and simulated.n == cfg.layout.n
        assert {t: z.size for t, z in simulated.zero_readings.items()} == {1: 2, 2: 2}
        np.testing.assert_array_equal(simulated.U, cfg.layout.U)
