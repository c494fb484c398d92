"""Fuzzing the log-posterior: any parameter vector gives a finite value or -inf.

10^5 random vectors (prior draws, wide and extreme magnitudes of either sign,
subnormals, zeros, NaN and infinities) through ``LogPosterior.__call__`` and
``natural_log_posterior`` for several priors and likelihoods: never NaN, never
+inf, never an exception or a floating-point warning (warnings are errors in this
suite). Random sensor designs: invalid ones raise the documented ``DesignError`` (a
``ValueError``) at construction; valid ones, with data inside their model domain,
give finite or -inf log-posteriors the same way.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from bayes_tactile.data.csv_reader import load_dataset
from bayes_tactile.data.measurements import dataset_from_arrays
from bayes_tactile.inference.likelihood import (
    DEFAULT_LIKELIHOOD,
    LikelihoodConfig,
    ObservableLikelihood,
)
from bayes_tactile.inference.posterior import LogPosterior
from bayes_tactile.inference.priors.files import load_prior
from bayes_tactile.physics import model
from bayes_tactile.physics.design import PAPER, U_OVER_H_MAX, DesignError, SensorDesign

TABLE1 = load_dataset("paper-table1")
SPECIAL = np.array(
    [0.0, -0.0, 5e-324, -5e-324, 2.2e-308, -2.2e-308, 1.0, -1.0, 1e308, -1e308,
     np.finfo(float).max, -np.finfo(float).max, np.inf, -np.inf, np.nan]
)  # fmt: skip


def hostile_vectors(lp: LogPosterior, rng: np.random.Generator, m: int) -> np.ndarray:
    """(m, ndim) sampler coordinates: a quarter each of prior draws, perturbed draws,
    random magnitudes 1e-320..1e308 of either sign, and draws with special values."""
    draws = lp.to_sampler(lp.pack(lp.prior.sample(rng, m)))
    kind = rng.integers(0, 4, size=m)
    out = draws.copy()
    out[kind == 1] += rng.normal(size=(int((kind == 1).sum()), lp.ndim)) * 10.0 ** rng.uniform(
        -3, 3, size=(int((kind == 1).sum()), lp.ndim)
    )
    n2 = int((kind == 2).sum())
    out[kind == 2] = rng.choice([-1.0, 1.0], size=(n2, lp.ndim)) * 10.0 ** rng.uniform(
        -320, 308, size=(n2, lp.ndim)
    )
    special = kind == 3
    hit = special[:, None] & (rng.random((m, lp.ndim)) < 0.4)
    out[hit] = rng.choice(SPECIAL, size=int(hit.sum()))
    return out


def check_values(values: np.ndarray, m: int) -> None:
    assert values.shape == (m,) and values.dtype == np.float64
    assert not np.isnan(values).any()
    assert not np.isposinf(values).any()


CASES = {
    "paper default": ("weakly-informative", DEFAULT_LIKELIHOOD),
    "literature, all noise sampled": (
        "pdms-literature",
        LikelihoodConfig(
            (
                ObservableLikelihood("F", family="student_t", nu_sampled=True),
                ObservableLikelihood(
                    "dC", family="student_t", noise="proportional", nu_sampled=True
                ),
            )
        ),
    ),
    "paper-fe, proportional force noise": (
        "paper-fe",
        LikelihoodConfig(
            (
                ObservableLikelihood("F", family="normal", noise="proportional"),
                ObservableLikelihood("dC", family="normal", sigma=0.1e-15),
            )
        ),
    ),
}


@pytest.mark.parametrize("case", list(CASES))
def test_hundred_thousand_vectors_give_finite_or_minus_inf(case):
    prior_name, likelihood = CASES[case]
    lp = LogPosterior(TABLE1, PAPER, load_prior(prior_name), likelihood)
    rng = np.random.default_rng(len(case))
    m = 100_000 // len(CASES) + 1
    u = hostile_vectors(lp, rng, m)
    values = lp(u)
    check_values(values, m)
    assert np.isfinite(values).mean() > 0.1 and np.isneginf(values).mean() > 0.1
    with np.errstate(over="ignore", invalid="ignore"):
        theta = np.where(lp.log_scale, np.exp(np.where(lp.log_scale, u, 0.0)), u)
    theta[rng.random(theta.shape) < 0.05] = rng.choice(SPECIAL, size=1)
    natural = lp.natural_log_posterior(theta)
    check_values(natural, m)
    # Single vectors (emcee's non-vectorised use, scipy.optimize) give plain floats.
    for row in u[:200]:
        one = lp(row)
        assert np.ndim(one) == 0 and not math.isnan(one) and one != math.inf
    assert lp(np.empty((0, lp.ndim))).shape == (0,)


def test_wrong_number_of_columns_is_a_clear_error():
    lp = LogPosterior(TABLE1, PAPER, load_prior("weakly-informative"), DEFAULT_LIKELIHOOD)
    with pytest.raises(ValueError, match="columns, expected"):
        lp(np.zeros((3, lp.ndim + 1)))
    with pytest.raises(ValueError, match="columns, expected"):
        lp.natural_log_posterior(np.zeros(lp.ndim - 1))


# -- random designs ------------------------------------------------------------------

HOSTILE = st.sampled_from(
    [0.0, -1e-3, -0.0, math.nan, math.inf, -math.inf, 1e308, True, "1e-3", None]
)
LENGTH = st.floats(min_value=1e-7, max_value=1e-1)
FIELDS = ("H", "L_p", "w_p", "T_e", "T_p", "S_b", "D_e", "D_p", "w_e")


@st.composite
def designs(draw):
    """Field values around a random scale; about half the designs break a rule."""
    scale = draw(st.floats(min_value=1e-5, max_value=1e-1))
    values = {name: scale * draw(st.floats(min_value=0.01, max_value=3.0)) for name in FIELDS}
    values["eps_r"] = draw(st.floats(min_value=0.5, max_value=20.0))
    if draw(st.booleans()):
        # A plausible layout: electrode inside the layer, under the punch.
        values["H"] = scale
        values["S_b"] = scale * draw(st.floats(min_value=0.05, max_value=0.6))
        values["T_e"] = scale * draw(st.floats(min_value=0.01, max_value=0.3))
        values["T_p"] = scale * draw(st.floats(min_value=0.01, max_value=1.0))
        values["D_p"] = scale * draw(st.floats(min_value=0.01, max_value=2.0))
        values["D_e"] = scale * draw(st.floats(min_value=1e-4, max_value=0.2))
        values["L_p"] = (values["D_p"] / 2 + values["D_e"]) * draw(
            st.floats(min_value=1.01, max_value=5.0)
        )
        values["eps_r"] = draw(st.floats(min_value=1.0, max_value=20.0))
    if draw(st.integers(0, 3)) == 0:
        values[draw(st.sampled_from((*FIELDS, "eps_r")))] = draw(HOSTILE)
    return values


@settings(max_examples=120)
@given(values=designs(), seed=st.integers(0, 2**32 - 1))
# Found by this test: a 1e308 m layer made U / D_e overflow in the capacitance basis.
@example(
    values={
        "H": 1e308,
        "L_p": 0.078125,
        "w_p": 0.0625,
        "T_e": 0.015625,
        "T_p": 0.0625,
        "S_b": 0.03125,
        "D_e": 0.0078125,
        "D_p": 0.0625,
        "w_e": 0.0625,
        "eps_r": 1.0,
    },
    seed=1,
)
def test_random_designs_refuse_or_give_finite_or_minus_inf(values, seed):
    try:
        design = SensorDesign(**values)
    except DesignError:
        return  # the documented refusal (a ValueError), at construction
    rng = np.random.default_rng(seed)
    H = design.H
    U = np.sort(rng.uniform(0.01, 0.99, size=6)) * U_OVER_H_MAX * H
    U = np.unique(U)
    with np.errstate(all="ignore"):
        F = model.contact_force(U, 2.2e5, design)
        dC = model.capacitance_change(U, 0.25, -0.27, design)
    if not (np.all(np.isfinite(F)) and np.all(np.isfinite(dC))):
        return  # the forward model itself overflows for this geometry; no data to fit
    F = F * (1 + 0.05 * rng.standard_normal(U.size))
    dC = dC * (1 + 0.05 * rng.standard_normal(U.size))
    data = dataset_from_arrays(U, F, dC)
    lp = LogPosterior(data, design, load_prior("weakly-informative"), DEFAULT_LIKELIHOOD)
    u = hostile_vectors(lp, rng, 500)
    check_values(lp(u), 500)
    # Data outside the model's domain are refused when the posterior is built.
    outside = dataset_from_arrays(np.array([0.5, 0.95]) * H, np.ones(2), -np.ones(2) * 1e-15)
    with pytest.raises(ValueError, match="outside the model's domain"):
        LogPosterior(outside, design, load_prior("weakly-informative"), DEFAULT_LIKELIHOOD)


def test_log_ratio_of_the_capacitance_basis_never_overflows():
    """log(U / D_e) is the quotient's log where it is representable, else log U - log D_e."""
    from bayes_tactile.physics.model import _log_ratio

    U = np.array([30e-6, 150e-6, 1e307, 8e307, 1e-300])
    with np.errstate(all="raise"):
        got = _log_ratio(U, 1e-3)
        tiny = _log_ratio(np.array([1e-300]), 1e300)
    # Unchanged, bit for bit, where the quotient is representable.
    np.testing.assert_array_equal(got[:2], np.log(U[:2] / 1e-3))
    np.testing.assert_allclose(got[2:], np.log(U[2:]) - np.log(1e-3), rtol=1e-15)
    np.testing.assert_allclose(tiny, np.log(1e-300) - np.log(1e300), rtol=1e-15)
