"""Simulation-based calibration: the rank statistics, and SBCs that must pass and must fail.

The SBC runs use a one-parameter problem, so that 30 replicates with short chains
run in seconds and their statistics can be worked out by hand: the force alone,
C1 ~ Normal(140 kPa, 40 kPa) sampled, C2, q and gamma fixed by the prior, and the
force noise fixed at sigma = 0.3 N in the likelihood. The force is linear in
mu0 = C1 - C2 (eq. 10), so the posterior is Gaussian and every quantity used for a
tolerance below is closed form.
"""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from bayes_tactile.cli.app import main
from bayes_tactile.data.csv_reader import load_dataset
from bayes_tactile.inference.likelihood import LikelihoodConfig, ObservableLikelihood
from bayes_tactile.io.errors import ConfigError
from bayes_tactile.physics import model
from bayes_tactile.physics.design import PAPER
from bayes_tactile.workflows.campaign.execute import run_members
from bayes_tactile.workflows.sbc.config import load_sbc_config
from bayes_tactile.workflows.sbc.ranks import rank_of_truth, thin_evenly
from bayes_tactile.workflows.sbc.runner import run_sbc
from bayes_tactile.workflows.sbc.simulate import dataset_csv, plan_replicates, simulate_observations
from bayes_tactile.workflows.sbc.uniformity import (
    MISCALIBRATION_SD_RATIO,
    chi_square_power,
    chi_square_uniformity,
    default_bins,
    ecdf_band_test,
    holm,
    minimum_replicates,
    narrow_posterior_rank_probabilities,
    simultaneous_band,
    uniformity_report,
)

from .calib_helpers import FIXED_C2_Q_GAMMA

PRIOR_MU, PRIOR_SD = 140e3, 40e3  # Pa
SIGMA_FIT = 0.3  # N
L = 19
N_REPLICATES = 30
SAMPLER = {
    "ensembles": 2,
    "walkers": 8,
    "chunk": 300,
    "check_every": 100,
    "max_steps": 300,
    "stop_early": False,
    "prior_draws": 100,
    "progress": False,
}


def test_holm_and_chi_square_by_hand():
    # Sorted 0.005, 0.01, 0.03, 0.04 times 4, 3, 2, 1, kept monotone: 0.02, 0.03, 0.06, 0.06.
    assert holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    # Counts 9, 3, 3, 3, 12 in 5 bins of 4 ranks (L = 19): (9 + 9 + 9 + 9 + 36) / 6 = 12.
    ranks = np.repeat([0, 4, 8, 12, 16], [9, 3, 3, 3, 12])
    chi2, df, p = chi_square_uniformity(ranks, 19, 5)
    assert (chi2, df) == (12.0, 4) and p == pytest.approx(stats.chi2.sf(12.0, 4))
    assert default_bins(30, 19) == 5 and default_bins(200, 99) == 20 and default_bins(10, 99) == 2
    with pytest.raises(ValueError, match="does not divide"):
        chi_square_uniformity(ranks, 19, 3)


def test_rank_and_thinning():
    rng = np.random.default_rng(0)
    draws = np.arange(100.0)
    assert thin_evenly(draws, 5).tolist() == [0.0, 25.0, 50.0, 74.0, 99.0]
    assert rank_of_truth(np.array([1.0, 2.0, 3.0]), 2.5, rng) == 2
    # Ties are broken uniformly: truth equal to all 3 draws gives ranks 0..3.
    ties = {rank_of_truth(np.ones(3), 1.0, rng) for _ in range(200)}
    assert ties == {0, 1, 2, 3}
    with pytest.raises(ValueError, match="fewer than the L = 200"):
        thin_evenly(draws, 200)


def test_simultaneous_band_has_its_nominal_coverage():
    """Uniform ranks leave the 95% simultaneous band in about 5% of samples.

    Tolerance: 4 sd of the two Monte-Carlo errors, the estimate here (4000 samples)
    and the band's own level (5000 simulations), sqrt(a (1 - a) (1/4000 + 1/5000)).
    Discrete ranks make the band slightly conservative (it never exceeds its level
    by more than the noise).
    """
    n, alpha = 30, 0.05
    band = simultaneous_band(n, L, alpha, np.random.default_rng(1), simulations=5000)
    rng = np.random.default_rng(2)
    counts = np.cumsum(rng.multinomial(n, np.full(L + 1, 1 / (L + 1)), size=4000), axis=1)[:, :-1]
    outside = np.mean(np.any((counts < band.lower) | (counts > band.upper), axis=1))
    tolerance = 4 * np.sqrt(alpha * (1 - alpha) * (1 / 4000 + 1 / 5000))
    assert abs(outside - alpha) < tolerance
    # The test's p-value agrees with the band: inside exactly when p > alpha (up to ties).
    ranks = rng.integers(0, L + 1, n)
    inside, p = ecdf_band_test(ranks, band)
    assert inside == (p > alpha) or abs(p - alpha) < 0.01


def test_simulated_dataset_round_trips_and_has_the_likelihoods_noise(tmp_path):
    U = load_dataset("paper-table1").U
    truth = {"C1": 140e3, "C2": -79.06e3, "q": 0.25, "gamma": -0.27, "sigma_dC": 0.2e-15}
    likelihood = LikelihoodConfig(
        (ObservableLikelihood("F", sigma=SIGMA_FIT), ObservableLikelihood("dC"))
    )
    obs = simulate_observations(np.random.default_rng(3), truth, U, PAPER, likelihood)
    path = tmp_path / "sim.csv"
    path.write_bytes(dataset_csv(U, obs, {"name": "sim"}))
    back = load_dataset(path)
    assert (
        np.array_equal(back.U, U)
        and np.array_equal(back.F, obs["F"])
        and np.array_equal(back.dC, obs["dC"])
    )
    # Residuals of 4000 simulated force sets: sd sigma_F, to 4 sd of a sample sd (sd / sqrt(2 n)).
    rng = np.random.default_rng(4)
    F = np.array(
        [simulate_observations(rng, truth, U, PAPER, likelihood)["F"] for _ in range(4000)]
    )
    residual = F - model.contact_force(U, truth["C1"] - truth["C2"], PAPER)
    assert abs(residual.std() / SIGMA_FIT - 1) < 4 / np.sqrt(2 * residual.size)
    assert abs(residual.mean()) < 4 * SIGMA_FIT / np.sqrt(residual.size)


def _write_problem(folder: Path, *, simulate_sigma: float | None, name: str) -> Path:
    (folder / "prior.toml").write_text(
        textwrap.dedent(f"""
        [C1]
        distribution = "normal"
        mu = {PRIOR_MU / 1e3}
        sigma = {PRIOR_SD / 1e3}
        unit = "kPa"
{FIXED_C2_Q_GAMMA}
        """)
    )
    sampler = "\n".join(f"{k} = {json.dumps(v)}" for k, v in SAMPLER.items())
    (folder / "force.toml").write_text(
        textwrap.dedent("""
        name = "force"
        [data]
        dataset = "paper-table1"
        [prior]
        file = "prior.toml"
        [likelihood]
        observables = ["F"]
        [likelihood.F]
        family = "normal"
        sigma = %s
        sigma_unit = "N"
        [sampler]
        """)
        % SIGMA_FIT
        + sampler
        + "\n"
    )
    text = (
        f'name = "{name}"\nrun = "force.toml"\nreplicates = {N_REPLICATES}\ndraws = {L}\nseed = 5\n'
    )
    text += 'parameters = ["C1"]\n'
    if simulate_sigma is not None:
        text += (
            '[simulate.likelihood]\nobservables = ["F"]\n'
            f'F = {{ family = "normal", sigma = {simulate_sigma}, sigma_unit = "N" }}\n'
        )
    path = folder / f"{name}.toml"
    path.write_text(text)
    return path


def test_sbc_of_the_correct_pipeline_is_not_rejected_and_resumable(tmp_path, capsys):
    """30 replicates: the 1% test does not reject, their mean is L / 2, nothing runs twice.

    Tolerances: a calibrated pipeline is rejected with probability 1% (the test's
    level; the seeds are fixed, so the outcome is reproducible); the mean of N
    uniform ranks on 0..L has sd sqrt(((L + 1)^2 - 1) / 12 / N), and 4 sd is allowed.
    30 replicates are below the minimum (72 for L = 19, one parameter), so the
    verdict is "too few replicates", not "calibrated", everywhere it is shown.
    """
    config = _write_problem(tmp_path, simulate_sigma=None, name="sbc-ok")
    result = run_sbc(config, workers=2, progress=False)
    assert result.complete and sum(result.counts.values()) == N_REPLICATES
    ranks = result.ranks["C1"]
    assert ranks.shape == (N_REPLICATES,) and ranks.min() >= 0 and ranks.max() <= L
    sd_mean = np.sqrt(((L + 1) ** 2 - 1) / 12 / N_REPLICATES)
    assert abs(ranks.mean() - L / 2) < 4 * sd_mean
    test = result.report["parameters"]["C1"]
    assert result.report["bins"] == 5 and sum(test["counts"]) == N_REPLICATES
    assert not test["rejected"] and test["p_holm"] >= 0.01 and test["ecdf_inside_band"]
    assert result.report["min_replicates"] == minimum_replicates(L, alpha=0.01, n_parameters=1)
    assert result.report["min_replicates"] > N_REPLICATES
    assert test["decision"] == "too few to test" and not result.report["calibrated"]
    assert result.report["verdict"] == "too few replicates"
    for row in result.rows:
        assert row["draws_available"] >= L
        truth = json.loads((tmp_path / "sbc-ok" / row["directory"] / "truth.json").read_text())
        assert truth["truth"]["C1"] == row["truth_C1"]
    summary = json.loads(result.outputs["summary"].read_text())
    assert summary["uniformity"]["parameters"]["C1"]["p"] == test["p"]
    readme = result.outputs["readme"].read_text()
    assert "too few replicates to test" in readme and "no parameter rejected" not in readme
    page = result.outputs["report"].read_text(encoding="utf-8")
    assert "TOO FEW REPLICATES TO TEST" in page and "PASS: uniform" not in page
    # The command line says so too, and fails (analysis of the finished replicates only).
    assert main(["sbc", str(config), "--no-run", "--no-progress"]) == 1
    out = capsys.readouterr().out
    assert "TOO FEW REPLICATES TO TEST: 30 finished" in out and "calibrated" not in out
    assert "too few to test" in out and "uniform" not in out

    # Resumable: the same plan finds every replicate finished and runs nothing.
    assert run_members([r.member for r in plan_replicates(load_sbc_config(config))]) == {}
    assert all(row["attempts"] == 1 for row in result.rows)


def _power_of_the_mismatch(simulate_sigma: float) -> float:
    """Power of the 1% chi-square test (5 bins, 30 replicates) against this mismatch.

    The fit's posterior is N(m, s^2) with s^-2 = 1/PRIOR_SD^2 + sum(K^2)/SIGMA_FIT^2
    (K = F / mu0 at Table 1's displacements); with data simulated at simulate_sigma,
    truth - m is Gaussian with sd sqrt((1 - w)^2 PRIOR_SD^2 + w^2 simulate_sigma^2 /
    sum(K^2)), w the weight of the data. The rank's fraction is Phi((truth - m) / s), so
    the bin probabilities are closed form, and Pearson's statistic is non-central
    chi-square with lambda = N sum((p - 1/B)^2 / (1/B)).
    """
    K = model.force_per_mu0(load_dataset("paper-table1").U, PAPER)
    info = float(K @ K)
    s = (1 / PRIOR_SD**2 + info / SIGMA_FIT**2) ** -0.5
    w = (info / SIGMA_FIT**2) * s**2
    spread = np.sqrt((1 - w) ** 2 * PRIOR_SD**2 + w**2 * simulate_sigma**2 / info) / s
    edges = stats.norm.ppf(np.linspace(0, 1, 6)) / spread
    p = np.diff(stats.norm.cdf(edges))
    lam = N_REPLICATES * float(np.sum((p - 0.2) ** 2 / 0.2))
    return float(stats.ncx2.sf(stats.chi2.isf(0.01, 4), 4, lam))


def test_sbc_detects_a_fit_with_the_wrong_noise_level(tmp_path):
    """Data simulated with sigma = 3 N, fitted with sigma fixed at 0.3 N: rejected.

    The posterior is ten times too narrow, so the ranks pile up at 0 and L. The
    design has power above 0.99 at the 1% level (closed form, checked first), so a
    pass here would mean the SBC cannot see a miscalibrated sampler.
    """
    assert _power_of_the_mismatch(3.0) > 0.99
    config = _write_problem(tmp_path, simulate_sigma=3.0, name="sbc-wrong")
    assert load_sbc_config(config).misspecified
    status = main(["sbc", str(config), "--workers", "2", "--no-progress"])
    assert status == 1  # the command fails on a miscalibrated pipeline
    summary = json.loads((tmp_path / "sbc-wrong" / "report" / "sbc.json").read_text())
    test = summary["uniformity"]["parameters"]["C1"]
    assert test["rejected"] and test["p_holm"] < 0.01 and not summary["uniformity"]["calibrated"]
    assert not test["ecdf_inside_band"]
    counts = test["counts"]
    assert counts[0] + counts[-1] > counts[1] + counts[2] + counts[3]  # U shape: too narrow
    page = (tmp_path / "sbc-wrong" / "report" / "index.html").read_text(encoding="utf-8")
    assert "MISCALIBRATED" in page and "DELIBERATE MISMATCH" in page


def test_sbc_file_refuses_other_observables(tmp_path):
    config = _write_problem(tmp_path, simulate_sigma=None, name="sbc-bad")
    config.write_text(config.read_text() + '[simulate.likelihood]\nobservables = ["F", "dC"]\n')
    with pytest.raises(ConfigError, match="give the same observables"):
        load_sbc_config(config)


def test_the_minimum_number_of_replicates_is_where_the_test_reaches_half_power():
    """The derivation of minimum_replicates, checked against the test itself.

    Ranks are drawn as SBC would see them with a posterior 1.5 times too narrow
    (truth m + s Z, the L draws Normal(m, (s / 1.5)^2): rank ~ Binomial(L,
    Phi(1.5 Z))), 4000 times, and the chi-square test of the report is applied.
    Its rejection rate at the minimum must agree with chi_square_power and reach
    50%, up to Monte Carlo error: 4 sd of a proportion near 0.5 over 4000 samples,
    4 * 0.5 / sqrt(4000) = 0.032, plus the simulation error of chi_square_power
    itself (0.0035). One replicate fewer, chi_square_power is below 50%.
    """
    rng = np.random.default_rng(14)
    n_min = minimum_replicates(L, alpha=0.01, n_parameters=1)
    assert n_min == 72  # the figure stated in the docstring
    assert np.allclose(narrow_posterior_rank_probabilities(L, 1.0), 1 / (L + 1), atol=1e-12)
    tolerance = 4 * 0.5 / np.sqrt(4000) + 0.0035

    def rejection_rate(n: int) -> float:
        z = rng.standard_normal((4000, n))
        ranks = rng.binomial(L, stats.norm.cdf(MISCALIBRATION_SD_RATIO * z))
        bins = default_bins(n, L)
        return float(np.mean([chi_square_uniformity(r, L, bins)[2] < 0.01 for r in ranks]))

    at_min = rejection_rate(n_min)
    assert abs(at_min - chi_square_power(n_min, L, default_bins(n_min, L), 0.01)) < tolerance
    assert at_min > 0.5 - tolerance
    assert chi_square_power(n_min - 1, L, default_bins(n_min - 1, L), 0.01) < 0.5
    assert chi_square_power(30, L, 5, 0.01) < 0.15  # why 30 replicates cannot pass
    # Holm over seven parameters: each is tested at 1% / 7, so more replicates are needed.
    assert minimum_replicates(L, alpha=0.01, n_parameters=7) > n_min
    assert minimum_replicates(L, alpha=0.01, n_parameters=1, bins=2) is None


def test_uniform_ranks_pass_only_from_the_minimum_number_of_replicates():
    """The same uniform ranks: too few to test one replicate below the minimum, calibrated at it.

    The ranks are uniform draws (seeded); the 1% test does not reject them (checked:
    p_holm >= 0.01 on both sides), so only the number of replicates differs.
    """
    n_min = minimum_replicates(L, alpha=0.01, n_parameters=1)
    ranks = np.random.default_rng(3).integers(0, L + 1, n_min)
    below = uniformity_report({"C1": ranks[:-1]}, L, rng=np.random.default_rng(0), simulations=500)
    at = uniformity_report({"C1": ranks}, L, rng=np.random.default_rng(0), simulations=500)
    for report in (below, at):
        assert report["min_replicates"] == n_min and report["parameters"]["C1"]["p_holm"] >= 0.01
    assert below["verdict"] == "too few replicates" and not below["calibrated"]
    assert below["parameters"]["C1"]["decision"] == "too few to test"
    assert at["verdict"] == "calibrated" and at["calibrated"]
    assert at["parameters"]["C1"]["decision"] == "uniform"
    # A rejection counts whatever the number of replicates (the level holds for any n).
    piled = np.repeat([0, L], 10)
    few = uniformity_report({"C1": piled}, L, rng=np.random.default_rng(0), simulations=500)
    assert few["verdict"] == "miscalibrated" and few["parameters"]["C1"]["decision"] == "rejected"


def test_a_run_file_with_a_relative_sensor_file_is_simulated_from_anywhere(tmp_path):
    # The shipped runs/paper-table1.toml names its sensor as "../sensors/paper-20um.toml";
    # the replicate run files are written elsewhere, so the path must be resolved
    # against the run file's folder (it was looked for under the output folder).
    from bayes_tactile.workflows.sbc.config import load_sbc_config

    repo = Path(__file__).resolve().parents[1]
    cfg = load_sbc_config(repo / "runs" / "sbc-default.toml", out=tmp_path / "out")
    sensor = Path(cfg.run_document["sensor"]["file"])
    assert sensor.is_absolute() and sensor == (repo / "sensors" / "paper-20um.toml").resolve()
    assert (
        cfg.run.sensor.design
        == load_sbc_config(repo / "runs" / "sbc-default.toml").run.sensor.design
    )
