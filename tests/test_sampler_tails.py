"""The adaptive sampler in the tails: heavy tails and a funnel against exact values,
and the independence proposal's Pareto k that decides whether phase 2 may use it.

Tail probabilities through the sampler layer (``run_ensembles`` on small targets, the
default settings): a 2-D Student-t with 3 degrees of freedom (``|x|^2 / 2`` is
F(2, 3)) and a 2-D Neal's funnel (``v ~ N(0, 3)``, ``x | v ~ N(0, exp(v / 2))``).
Tolerance: 4 Monte Carlo SEs of a probability, ``sqrt(p (1 - p) / ESS)`` with the
ESS of the indicator from the run's own ensemble estimator (a normal 4-sigma band:
a false failure about once in 16,000).
"""

import numpy as np
import pytest
from scipy import stats

from bayes_tactile.inference.convergence import ensemble_ess
from bayes_tactile.inference.sampler.adapt import (
    MIXED_WEIGHTS,
    PROPOSAL_K_MAX,
    IndependenceMove,
    proposal_mode,
    proposal_pareto_k,
    second_phase_moves,
)
from bayes_tactile.inference.sampler.driver import run_ensembles
from bayes_tactile.inference.sampler.settings import SamplerSettings


def _student_t3(u):
    return -2.5 * np.log1p(np.sum(u**2, axis=1) / 3.0)


def _funnel(u):
    v, x = u[:, 0], u[:, 1]
    with np.errstate(over="ignore"):
        return -0.5 * (v / 3.0) ** 2 - 0.5 * x**2 * np.exp(-v) - 0.5 * v


def _funnel_tail(t):
    """P(|x| > t) of the funnel: E_v[2 Phi(-t / exp(v / 2))], by quadrature in v."""
    v = np.linspace(-25.0, 25.0, 20001)
    return float(np.trapezoid(stats.norm.pdf(v, 0, 3) * 2 * stats.norm.sf(t / np.exp(v / 2)), v))


CASES = {
    "student_t3": (
        _student_t3,
        [
            (lambda d: np.hypot(d[..., 0], d[..., 1]) > 5, stats.f.sf(12.5, 2, 3)),
            (lambda d: np.hypot(d[..., 0], d[..., 1]) > 10, stats.f.sf(50.0, 2, 3)),
        ],
    ),
    "funnel": (
        _funnel,
        [
            (lambda d: d[..., 0] < -5, stats.norm.cdf(-5 / 3)),  # the neck
            (lambda d: d[..., 0] > 5, stats.norm.cdf(-5 / 3)),  # the wide end
            (lambda d: np.abs(d[..., 1]) > 20, _funnel_tail(20.0)),
        ],
    ),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_tail_probabilities_match_exact(case):
    target, tails = CASES[case]
    settings = SamplerSettings(seed=3, progress=False, max_steps=4000)
    prior = lambda rng, n: 3.0 * rng.standard_normal((n, 2))  # noqa: E731
    result = run_ensembles(target, ("a", "b"), prior, settings)
    assert result.converged
    assert result.proposal_k is not None and result.proposal_mode is not None
    W = settings.walkers
    # (ensembles, steps * walkers, 2), step-major as posterior.nc.
    draws = np.stack([c.chain[result.origin :].reshape(-1, 2) for c in result.chains])
    for indicator, exact in tails:
        hit = indicator(draws).astype(float)
        p = hit.mean()
        se = np.sqrt(exact * (1 - exact) / ensemble_ess(hit, W, "mean"))
        assert abs(p - exact) < 4 * se, (case, p, exact, se)


def test_proposal_pareto_k_flags_tails_lighter_than_the_posterior():
    # Draws of a Student-t with 2 degrees of freedom (density ~ r^-3) and a proposal
    # of its scale (the defensive t5 mixture, density ~ r^-6): p/q ~ r^3 grows without
    # bound, P(p/q > w) ~ w^(-2/3), so the true k is 1.5. Gaussian draws under the same
    # proposal: p/q is bounded, k < 0.5. Over 4 x 4,800 independent draws the k
    # estimate's sd is below 0.1 (Vehtari et al. 2024, Fig. 3): both far from 0.7.
    rng = np.random.default_rng(2)
    K, steps, W = 4, 300, 32
    proposal = IndependenceMove(np.zeros((K, 1)), np.ones((K, 1, 1)))
    heavy = stats.t.rvs(2, size=(K, steps, W, 1), random_state=rng)
    light = rng.standard_normal((K, steps, W, 1))
    k_heavy = proposal_pareto_k(proposal, heavy, stats.t.logpdf(heavy[..., 0], 2), steps)
    k_light = proposal_pareto_k(proposal, light, stats.norm.logpdf(light[..., 0]), steps)
    assert np.all(k_heavy > PROPOSAL_K_MAX), k_heavy
    assert np.all(k_light < 0.5), k_light


def test_proposal_mode_follows_the_pareto_k():
    assert proposal_mode(np.array([0.2, 0.4])) == "independence"
    assert proposal_mode(np.array([0.2, 0.6])) == "mixed"
    assert proposal_mode(np.array([0.2, 0.9])) == "differential evolution"
    assert proposal_mode(np.array([0.2, np.nan])) == "differential evolution"
    assert proposal_mode(None) == "differential evolution"
    proposal = IndependenceMove(np.zeros((1, 1)), np.ones((1, 1, 1)))
    mixed = second_phase_moves(proposal, 1, mode="mixed")
    assert [w for _, w in mixed] == list(MIXED_WEIGHTS.values())
    alone = second_phase_moves(proposal, 1, mode="differential evolution")
    assert [w for _, w in alone] == [0.8, 0.2]


def test_weights_too_uneven_to_fit_give_a_k_the_run_counts_as_untrusted():
    # Log-weights spanning thousands of nats (a proposal far narrower than the
    # posterior): ArviZ 0.23 gives k = inf, 1.x NaN (its weights overflowed before the
    # shift to a largest log-weight of 0; now its tail fit has nothing to fit). Either
    # way not finite: the mode is differential evolution, and summary.json holds null
    # for it, so the run is not failed for a non-finite result.
    from bayes_tactile.io.inference_data import pareto_k

    rng = np.random.default_rng(3)
    log_w = 300.0 * np.abs(stats.t.rvs(3, size=4000, random_state=rng))
    k = pareto_k(log_w)
    assert not np.isfinite(k)
    assert proposal_mode(np.array([0.3, k])) == "differential evolution"
    # Any constant factor leaves k as it is: the shift is exact.
    moderate = np.abs(rng.standard_normal(4000))
    assert pareto_k(moderate) == pytest.approx(pareto_k(moderate + 700.0), abs=1e-9)


def test_the_report_names_a_k_beyond_estimation():
    from bayes_tactile.reporting.html import Report
    from bayes_tactile.reporting.sections.diagnostics import _proposal_note

    report = Report("run")
    section = report.section("Sampler diagnostics")
    summary = {"proposal_pareto_k": [0.31, None], "proposal_mode": "differential evolution"}
    _proposal_note(section, summary)
    html = report.render()
    assert "0.31, beyond estimation" in html
    assert "differential-evolution and snooker moves alone" in html
