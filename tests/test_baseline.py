"""Tests of the deterministic least-squares baseline, bayes_tactile.inference.baseline (docs/paper.md §12)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from bayes_tactile.data.csv_reader import load_dataset
from bayes_tactile.data.measurements import dataset_from_arrays
from bayes_tactile.inference.baseline import fit_baseline, fit_capacitance, fit_force
from bayes_tactile.physics import model
from bayes_tactile.physics.design import PAPER

# Section 5.2 of the paper.
Q_PAPER, GAMMA_PAPER = 0.2469, -0.2720
# Stated mu0 (section 5.1); its own C10, C01 give 2 (70.25 + 39.53) = 219.56 kPa (docs/paper.md §7).
MU0_STATED, MU0_FROM_C = 224.02e3, 219.56e3


@pytest.fixture(scope="module")
def table1():
    return load_dataset("paper-table1")


@pytest.fixture(scope="module")
def fit(table1):
    return fit_baseline(table1, PAPER)


def independent_force_fit(U, F, design):
    """mu0 and its standard error by ordinary least squares through the origin (lstsq)."""
    X = model.contact_force(U, 1.0, design)[:, None]  # dF/dmu0, one column
    (mu0,), rss, _, _ = np.linalg.lstsq(X, F, rcond=None)
    s2 = float(rss[0]) / (F.size - 1)
    return mu0, np.sqrt(s2 * np.linalg.inv(X.T @ X)[0, 0])


def independent_capacitance_se(U, dC, p, gamma, design):
    """Standard errors of (q eps_r, gamma) from a central-difference Jacobian at the fit.

    Residuals in farads, r(theta) = eq. 12(q = p / eps_r, gamma) - dC. Relative step
    1e-6: truncation h^2/6 |r'''| ~ 1e-12 relative, rounding eps/h ~ 2e-10 relative.
    """

    def residual(theta):
        return model.capacitance_change(U, theta[0] / design.eps_r, theta[1], design) - dC

    theta = np.array([p, gamma])
    r0 = residual(theta)
    J = np.empty((U.size, 2))
    for j in range(2):
        h = 1e-6 * max(abs(theta[j]), 1.0)
        step = np.zeros(2)
        step[j] = h
        J[:, j] = (residual(theta + step) - residual(theta - step)) / (2 * h)
    s2 = float(r0 @ r0) / (U.size - 2)
    cov = s2 * np.linalg.inv(J.T @ J)
    return np.sqrt(np.diag(cov)), J, r0


# ---------------------------------------------------------------------------
# The paper's numbers
# ---------------------------------------------------------------------------


def test_capacitance_fit_reproduces_paper_q_and_gamma(fit):
    """q = 0.2469 (eps_r = 2.48) and gamma = -0.2720 to 2%.

    The paper's values are a least-squares fit to the same five points, printed to 4
    digits; eps_r = 2.48 is itself inferred to ~0.2% (docs/paper.md §5). The fit's own
    standard errors are ~8% (q) and ~18% (gamma), so 2% checks that the fit lands on
    the paper's minimum, not merely somewhere plausible.
    """
    assert fit.eps_r == 2.48
    assert fit.q == pytest.approx(Q_PAPER, rel=0.02)
    assert fit.gamma == pytest.approx(GAMMA_PAPER, rel=0.02)
    # Only the product q eps_r is identifiable (docs/paper.md §5).
    assert fit.q * fit.eps_r == pytest.approx(fit.q_eps_r, rel=1e-15)
    assert fit.q_se * fit.eps_r == pytest.approx(fit.q_eps_r_se, rel=1e-15)


def test_q_eps_r_does_not_depend_on_eps_r(table1, fit):
    other = fit_baseline(table1, dataclasses.replace(PAPER, eps_r=2.8))
    # The product is what the data determine; the optimiser converges to ~1e-15 in both,
    # so agreement is limited by the conditioning of the 2-parameter problem: 1e-8.
    assert other.q_eps_r == pytest.approx(fit.q_eps_r, rel=1e-8)
    assert other.gamma == pytest.approx(fit.gamma, rel=1e-8)
    assert other.q == pytest.approx(fit.q_eps_r / 2.8, rel=1e-8)


def test_force_fit_near_stated_mu0(fit):
    """The closed-form least squares of eq. 10 over all five points lands near 224 kPa.

    Table 1's forces are printed to 4-5 digits (< 1e-4 relative); the paper minimised
    the same squared error with Nelder-Mead (docs/paper.md §12). 0.5% covers the
    difference in procedure and is tight enough to tell 224.02 kPa from the 219.56 kPa
    of its own C10, C01 (2% apart).
    """
    assert fit.mu0_Pa == pytest.approx(MU0_STATED, rel=0.005)
    assert abs(fit.mu0_Pa / MU0_FROM_C - 1) > 0.005
    assert fit.n_force == fit.n_capacitance == 5


def test_standard_errors_match_independent_computation(table1, fit):
    mu0, mu0_se = independent_force_fit(table1.U, table1.F, PAPER)
    # lstsq (QR/SVD) and the closed form sum(KF)/sum(K^2) differ only by rounding of a
    # 5-term dot product: 1e-12 relative.
    assert fit.mu0_Pa == pytest.approx(mu0, rel=1e-12)
    assert fit.mu0_Pa_se == pytest.approx(mu0_se, rel=1e-12)

    se, J, r0 = independent_capacitance_se(table1.U, table1.dC, fit.q_eps_r, fit.gamma, PAPER)
    # The baseline's Jacobian is analytic (rounding only); this one is central
    # differences (~2e-10 relative). 1e-6 is what MINPACK's forward differences,
    # the baseline's Jacobian before, needed (~1e-8) and still holds.
    assert fit.q_eps_r_se == pytest.approx(se[0], rel=1e-6)
    assert fit.gamma_se == pytest.approx(se[1], rel=1e-6)
    # And the fit is a stationary point: the gradient J^T r vanishes relative to
    # |J| |r| (cosine between residual and each Jacobian column), to the
    # optimiser's 1e-15 tolerances plus the Jacobian's 2e-10: 1e-7.
    cosines = (J.T @ r0) / (np.linalg.norm(J, axis=0) * np.linalg.norm(r0))
    assert np.all(np.abs(cosines) < 1e-7), cosines


def test_residual_rms(table1, fit):
    F_pred = model.contact_force(table1.U, fit.mu0_Pa, PAPER)
    dC_pred = model.capacitance_change(table1.U, fit.q, fit.gamma, PAPER)
    # Recomputed from the returned estimates: a few roundings, 1e-12.
    assert fit.force_rms_N == pytest.approx(np.sqrt(np.mean((table1.F - F_pred) ** 2)), rel=1e-12)
    assert fit.capacitance_rms_F == pytest.approx(
        np.sqrt(np.mean((table1.dC - dC_pred) ** 2)), rel=1e-9
    )
    # The 90 um force (1.5792 N, docs/paper.md §8) dominates the force residual.
    resid = np.abs(table1.F - F_pred)
    assert int(np.argmax(resid)) == 2


def test_to_dict_has_all_fields(fit):
    d = fit.to_dict()
    assert {"mu0_Pa", "q_eps_r", "gamma", "mu0_Pa_se", "q_eps_r_se", "gamma_se"} <= set(d)
    assert d["mu0_Pa"] == fit.mu0_Pa


# ---------------------------------------------------------------------------
# Synthetic, noise-free data: the fit must recover the truth
# ---------------------------------------------------------------------------


@pytest.mark.parametrize(("mu0", "q", "gamma"), [(2.2e5, 0.2469, -0.272), (5e4, 2.1, 0.13)])
def test_noise_free_data_recovered(mu0, q, gamma):
    U = np.linspace(20e-6, 400e-6, 8)
    F = model.contact_force(U, mu0, PAPER)
    dC = model.capacitance_change(U, q, gamma, PAPER)
    ds = dataset_from_arrays(U, F=F, dC=dC)
    result = fit_baseline(ds, PAPER)
    # Closed form: a ratio of two dot products, 1e-13.
    assert result.mu0_Pa == pytest.approx(mu0, rel=1e-13)
    # Levenberg-Marquardt with 1e-15 tolerances on a zero-residual problem: 1e-9.
    assert result.q == pytest.approx(q, rel=1e-9)
    assert result.gamma == pytest.approx(gamma, rel=1e-9, abs=1e-12)
    # No noise, no uncertainty: standard errors at rounding level relative to the values.
    assert result.mu0_Pa_se < 1e-12 * mu0
    assert result.q_eps_r_se < 1e-7 * result.q_eps_r
    assert result.force_rms_N < 1e-12 * np.max(F)


def test_fit_force_and_capacitance_directly(table1):
    mu0, se, rms = fit_force(table1.U, table1.F, PAPER)
    assert se > 0 and rms > 0
    estimate, ses, crms = fit_capacitance(table1.U, table1.dC, PAPER)
    assert estimate.shape == ses.shape == (2,)
    assert np.all(ses > 0) and crms > 0


def test_baseline_needs_both_observables():
    ds = dataset_from_arrays([30e-6, 60e-6], F=[0.9, 1.7], name="force-only")
    with pytest.raises(ValueError, match=r"arrays:force-only: the baseline needs both F and dC"):
        fit_baseline(ds, PAPER)


def test_baseline_refuses_displacements_outside_domain():
    U = np.array([30e-6, 900e-6])  # 0.9 H > 0.8893 H
    ds = dataset_from_arrays(U, F=[0.9, 1.7], dC=[-1e-15, -2e-15])
    with pytest.raises(ValueError, match=r"U = 0\.0009 m is outside the model's domain"):
        fit_baseline(ds, PAPER)
