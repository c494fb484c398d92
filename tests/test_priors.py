"""Contracts of the prior registry, the prior files and the loader's refusals.

Monte-Carlo tolerances are 5 standard errors: 5 sd / sqrt(n) for a mean, and
5 sqrt((mu4 - var^2) / n) for a variance (mu4 the fourth central moment); with a
fixed seed each check is deterministic, and a correct implementation fails one of
them with probability about 6e-7.
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from scipy import integrate, stats

from bayes_tactile.inference.priors.distributions import (
    DISTRIBUTIONS,
    Affine,
    Fixed,
    HalfNormal,
    LogNormal,
    Normal,
    PriorError,
    StudentT,
    TruncNormal,
    Uniform,
    affine,
)
from bayes_tactile.inference.priors.files import (
    PRIORS_DIR,
    SHIPPED_PRIORS,
    load_prior,
    prior_from_mapping,
    prior_from_toml,
)
from bayes_tactile.inference.priors.joint import MIN_CONSTRAINT_PROBABILITY, Prior
from bayes_tactile.inference.priors.registry import PARAMETERS, POSITIVE_PARAMETERS
from bayes_tactile.io.errors import UserError

# --------------------------------------------------------------------------------------
# Registry distributions against independent scipy references
# --------------------------------------------------------------------------------------


def _reflected(frozen, scale):
    """Reference logpdf and cdf of ``scale * Y`` written from scratch (scale < 0)."""
    return (
        lambda x: frozen.logpdf(x / scale) - math.log(abs(scale)),
        lambda x: frozen.sf(x / scale),
    )


def _scaled(frozen, scale):
    return (
        lambda x: frozen.logpdf(x / scale) - math.log(abs(scale)),
        lambda x: frozen.cdf(x / scale),
    )


def _ref(frozen):
    return frozen.logpdf, frozen.cdf


# (distribution, reference (logpdf, cdf), reference frozen for moments or None)
CASES = {
    "uniform": (Uniform(-1.5, 2.5), _ref(stats.uniform(-1.5, 4.0)), stats.uniform(-1.5, 4.0)),
    "normal": (Normal(3.0, 0.7), _ref(stats.norm(3.0, 0.7)), stats.norm(3.0, 0.7)),
    "lognormal": (
        LogNormal(2.0, 0.4),
        _ref(stats.lognorm(0.4, scale=2.0)),
        stats.lognorm(0.4, scale=2.0),
    ),
    "truncnormal-lower": (
        TruncNormal(1.0, 2.0, lower=0.0),
        _ref(stats.truncnorm(-0.5, np.inf, loc=1.0, scale=2.0)),
        stats.truncnorm(-0.5, np.inf, loc=1.0, scale=2.0),
    ),
    "truncnormal-both": (
        TruncNormal(0.0, 1.0, lower=-0.5, upper=2.0),
        _ref(stats.truncnorm(-0.5, 2.0)),
        stats.truncnorm(-0.5, 2.0),
    ),
    "truncnormal-tail": (
        TruncNormal(0.0, 1.0, lower=6.0, upper=9.0),
        _ref(stats.truncnorm(6.0, 9.0)),
        stats.truncnorm(6.0, 9.0),
    ),
    "halfnormal": (HalfNormal(1.3), _ref(stats.halfnorm(scale=1.3)), stats.halfnorm(scale=1.3)),
    "student_t": (
        StudentT(10.0, -1.0, 0.5),
        _ref(stats.t(10.0, -1.0, 0.5)),
        stats.t(10.0, -1.0, 0.5),
    ),
    "student_t-heavy": (StudentT(1.5, 0.0, 2.0), _ref(stats.t(1.5, 0.0, 2.0)), None),
    "affine-C10-to-C1": (
        Affine(Normal(70.25e3, 14.05e3), 2.0),
        _scaled(stats.norm(70.25e3, 14.05e3), 2.0),
        stats.norm(140.5e3, 28.1e3),
    ),
    "affine-C01-to-C2-lognormal": (
        Affine(LogNormal(110e3, 0.65), -2.0),
        _reflected(stats.lognorm(0.65, scale=110e3), -2.0),
        None,
    ),
    "affine-negative-halfnormal": (
        Affine(HalfNormal(1.0), -0.5),
        _reflected(stats.halfnorm(), -0.5),
        None,
    ),
    "affine-negative-truncnormal": (
        Affine(TruncNormal(1.0, 1.0, lower=0.0), -2.0),
        _reflected(stats.truncnorm(-1.0, np.inf, loc=1.0, scale=1.0), -2.0),
        None,
    ),
}
CONTINUOUS = list(CASES)


def _interior(dist, n=41):
    return np.asarray(dist.ppf(np.linspace(0.001, 0.999, n)))


@pytest.mark.parametrize("case", CONTINUOUS)
def test_cdf_inverts_ppf(case):
    dist = CASES[case][0]
    u = np.concatenate([np.geomspace(1e-8, 0.5, 30), 1.0 - np.geomspace(1e-8, 0.5, 30)])
    np.testing.assert_allclose(dist.cdf(dist.ppf(u)), u, rtol=1e-8, atol=1e-13)
    x = _interior(dist)
    np.testing.assert_allclose(dist.ppf(dist.cdf(x)), x, rtol=1e-8, atol=1e-12 * np.abs(x).max())
    lo, hi = dist.support
    assert dist.ppf(0.0) == lo and dist.ppf(1.0) == hi
    assert np.isnan(dist.ppf([-0.1, 1.1, np.nan])).all()


@pytest.mark.parametrize("case", CONTINUOUS)
def test_density_integrates_to_one(case):
    dist = CASES[case][0]
    lo, hi = dist.support
    # Integrate in the standardised variable t = (x - median) / IQR, so that quad sees
    # an O(1) integrand whatever the physical scale (C1 in Pa is ~1e5), and break the
    # range at the quartiles so it sees where the mass is.
    q1, median, q3 = np.asarray(dist.ppf([0.25, 0.5, 0.75])).tolist()
    scale = q3 - q1

    def density(t):
        return float(scale * dist.pdf(median + scale * t))

    cuts = [
        (lo - median) / scale,
        (q1 - median) / scale,
        0.0,
        (q3 - median) / scale,
        (hi - median) / scale,
    ]
    total = abserr_total = 0.0
    for a, b in zip(cuts[:-1], cuts[1:], strict=True):
        value, abserr, info = integrate.quad(density, a, b, limit=200, full_output=1)[:3]
        assert info["last"] <= 200
        total += value
        abserr_total += abserr
    # Tolerance: quad's own error estimate, plus float rounding of the four-piece sum.
    assert abs(total - 1.0) <= abserr_total + 4e-15


@pytest.mark.parametrize("case", CONTINUOUS)
def test_the_one_log_density_agrees_with_scipy_logpdf(case):
    """The family's log density, per draw and through the joint prior, against scipy.

    Tolerance: the closed forms are a handful of float operations on both sides,
    each within half an ulp (1.1e-16 relative), in algebraically different orders
    (log x - log median against log(x / median), a precomputed log sigma); the
    largest difference seen is 5e-16 of max(|logpdf|, 1). rtol = atol = 1e-12 leaves
    room for another libm or scipy version, while any wrong constant or term (a
    missing log 2, a sigma for a variance) is >= 1e-3.
    """
    dist, (ref_logpdf, ref_cdf), _ = CASES[case]
    x = _interior(dist)
    expected = ref_logpdf(x)
    np.testing.assert_allclose(dist.logpdf(x), expected, rtol=1e-12, atol=1e-12)
    # The joint prior's column blocks call the same density (here as the gamma marginal).
    prior = Prior(
        source="t",
        parameters={"C1": Fixed(2.0), "C2": Fixed(1.0), "q": Fixed(1.0), "gamma": dist},
    )
    np.testing.assert_allclose(
        prior.log_density(x[:, None], ("gamma",)), expected, rtol=1e-12, atol=1e-12
    )
    np.testing.assert_allclose(dist.cdf(x), ref_cdf(x), rtol=1e-10, atol=1e-14)


QUADRATIC_CASES = [
    c for c in CONTINUOUS if type(CASES[c][0]) in (Normal, TruncNormal, HalfNormal, LogNormal)
]
#: Signed zeros, subnormals, the largest doubles, infinities and NaN of both signs.
HOSTILE = np.array(
    [0.0, -0.0, 5e-324, -5e-324, 1e-300, -1e-300, 1e150, -1e150, 1.7976931348623157e308]
    + [-1.7976931348623157e308, np.inf, -np.inf, np.nan, -np.nan]
)


def _hostile(dist, rng, n=4000):
    """Interior points, wide misses on both sides and :data:`HOSTILE`, shuffled."""
    x = np.concatenate(
        [
            _interior(dist, 400),
            rng.normal(size=n) * 10.0 * (abs(dist.mean) + dist.std),
            np.exp(rng.uniform(-740.0, 709.0, n)) * rng.choice([-1.0, 1.0], n),
            np.repeat(HOSTILE, 20),
        ]
    )
    return rng.permutation(x)


def _assert_same_doubles(got, expected):
    """Equal bit for bit (so signed zeros too), NaN where the other is NaN.

    A NaN's sign bit is not compared: np.log of a negative number gives +NaN or -NaN
    depending on whether numpy's SIMD loop or the C library evaluates it (an array
    or a 0-d value), and no caller sees it (logpdf and the joint prior return -inf).
    """
    got, expected = np.asarray(got, dtype=float), np.asarray(expected, dtype=float)
    assert got.shape == expected.shape
    nan = np.isnan(expected)
    np.testing.assert_array_equal(np.isnan(got), nan)
    np.testing.assert_array_equal(got[~nan].view(np.uint64), expected[~nan].view(np.uint64))


@pytest.mark.parametrize("case", QUADRATIC_CASES)
def test_quadratic_families_agree_with_scipy_on_hostile_values(case):
    """logpdf of the four quadratic families against scipy, far tails and edges included.

    Tolerance as in test_the_one_log_density_agrees_with_scipy_logpdf: a handful of
    correctly rounded operations on both sides in different orders, so a relative
    difference of a few 1e-16 of max(|logpdf|, 1) (the largest seen: 2.4e-16); the far
    tails reach |logpdf| ~ 1e305, hence rtol. Outside the support and for NaN both
    are -inf (scipy: NaN for NaN input). Left out, where scipy is the one that is off:
    subnormal x (lognorm's log(s x) loses bits there, and is -inf at 5e-324) and x
    within 1e-9 sigma of a finite support end but not on it (truncnorm standardises
    first, and (x - mu) / sigma can round onto the end from outside).
    """
    dist, (ref_logpdf, _), _ = CASES[case]
    x = _hostile(dist, np.random.default_rng(len(case)))
    near_end = np.zeros(x.shape, dtype=bool)
    for end in dist.support:
        if math.isfinite(end):
            near_end |= (x != end) & (np.abs(x - end) < 1e-9 * dist.std)
    x = x[~near_end & ~((x != 0.0) & (np.abs(x) < np.finfo(float).tiny))]
    with np.errstate(all="ignore"):
        expected = np.asarray(ref_logpdf(x), dtype=float)
    expected[np.isnan(expected)] = -np.inf
    got = dist.logpdf(x)
    assert np.isfinite(got).sum() >= 400 and np.isneginf(got).mean() > 0.05
    np.testing.assert_array_equal(np.isneginf(got), np.isneginf(expected))
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("case", [c for c in CONTINUOUS if not isinstance(CASES[c][0], Affine)])
def test_a_family_log_density_has_the_same_bits_in_every_layout(case):
    """One value per point whatever the shape of x and of the parameters, bit for bit.

    Scalar parameters on a 1-d x (what logpdf passes), (k,) rows on an (n, k) block
    (the joint prior's family blocks, Prior.log_density), per-entry arrays (the
    hierarchical conditionals of multi_design) and 0-d calls give the same doubles.
    """
    dist = CASES[case][0]
    family, k = type(dist), dist.parameters()
    x = _hostile(dist, np.random.default_rng(7 + len(case)), n=1000)[:2000]
    with np.errstate(all="ignore"):
        flat = family.log_density(x, **k)
        block = family.log_density(x.reshape(-1, 8), **{n: np.full(8, v) for n, v in k.items()})
        per_entry = family.log_density(x, **{n: np.full(x.shape, v) for n, v in k.items()})
        zero_d = [family.log_density(v, **k) for v in x[:300]]
    assert isinstance(zero_d[0], np.float64)
    _assert_same_doubles(block.ravel(), flat)
    _assert_same_doubles(per_entry, flat)
    _assert_same_doubles(zero_d, flat[:300])


def test_halfnormal_small_quantiles_keep_their_precision():
    # For u -> 0, ppf(u) = sigma sqrt(pi / 2) u (1 + O(u^2)); scipy's halfnorm.ppf
    # rounds (1 + u) / 2 and returns 0 below u ~ 1e-16, which is why HalfNormal has
    # its own erfinv quantile.
    u = np.array([1e-20, 1e-12])
    np.testing.assert_allclose(HalfNormal(2.0).ppf(u), 2.0 * math.sqrt(math.pi / 2) * u, rtol=1e-12)
    np.testing.assert_allclose(HalfNormal(2.0).cdf(HalfNormal(2.0).ppf(u)), u, rtol=1e-12)


def test_prior_error_is_a_user_error():
    assert issubclass(PriorError, UserError) and issubclass(PriorError, ValueError)


@pytest.mark.parametrize("case", [c for c in CONTINUOUS if CASES[c][2] is not None])
def test_mean_and_var_agree_with_scipy(case):
    dist, _, frozen = CASES[case]
    np.testing.assert_allclose(dist.mean, frozen.mean(), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(dist.var, frozen.var(), rtol=1e-8)


@pytest.mark.parametrize("case", [c for c in CONTINUOUS if c != "student_t-heavy"])
def test_sample_moments_within_monte_carlo_error(case):
    dist = CASES[case][0]
    n = 200_000
    x = dist.sample(np.random.default_rng(20180101), n)
    assert x.shape == (n,)
    lo, hi = dist.support
    assert np.all((x >= lo) & (x <= hi))
    # The excess kurtosis is the base's for an affine marginal (scale-invariant).
    frozen = (dist.base if isinstance(dist, Affine) else dist).frozen
    var = dist.var
    # Fourth central moment from the excess kurtosis: mu4 = (kurt + 3) var^2.
    mu4 = (float(frozen.stats(moments="k")) + 3.0) * var**2
    assert abs(x.mean() - dist.mean) <= 5.0 * math.sqrt(var / n)
    assert abs(x.var() - var) <= 5.0 * math.sqrt((mu4 - var**2) / n)
    # And the whole shape: a KS test, with a threshold that a correct sampler misses
    # with probability 1e-6.
    assert stats.kstest(x[:20_000], lambda v: dist.cdf(v)).pvalue > 1e-6


def test_student_t_moments_that_do_not_exist():
    assert math.isnan(StudentT(1.0, 0.0, 1.0).mean)
    assert math.isnan(StudentT(0.5, 0.0, 1.0).var)
    assert StudentT(1.5, 0.0, 1.0).var == math.inf
    assert StudentT(1.5, 2.0, 1.0).mean == 2.0


def test_student_t_logpdf_far_tail_is_finite():
    # log1p(t^2) must not overflow for |x| near the largest float.
    dist = StudentT(3.0, 0.0, 1.0)
    value = dist.logpdf(1e300)
    # Far out the density is C |x|^-(nu + 1), so logs differ by -(nu + 1) log(x2 / x1);
    # scipy itself overflows there, so the reference is taken at 1e100.
    expected = stats.t(3.0).logpdf(1e100) - 4.0 * math.log(1e200)
    assert np.isfinite(value) and value == pytest.approx(expected, rel=1e-12)


def test_registry_is_the_documented_one():
    assert list(DISTRIBUTIONS) == [
        "uniform",
        "normal",
        "lognormal",
        "truncnormal",
        "halfnormal",
        "student_t",
        "fixed",
    ]


def test_fixed_is_a_point_mass():
    dist = Fixed(0.25)
    assert dist.logpdf(0.25) == 0.0
    assert np.all(dist.logpdf([0.2, np.nan, np.inf, -np.inf]) == -np.inf)
    np.testing.assert_array_equal(dist.sample(np.random.default_rng(1), 5), np.full(5, 0.25))
    np.testing.assert_array_equal(dist.cdf([0.2, 0.25, 0.3]), [0.0, 1.0, 1.0])
    assert np.isnan(dist.cdf(np.nan))
    np.testing.assert_array_equal(dist.ppf([0.0, 0.5, 1.0]), [0.25, 0.25, 0.25])
    assert np.isnan(dist.ppf(2.0))
    assert (dist.mean, dist.var, dist.support) == (0.25, 0.0, (0.25, 0.25))
    assert dist.frozen is None


def test_scalar_in_scalar_out_and_shapes_preserved():
    dist = Normal(0.0, 1.0)
    assert np.ndim(dist.logpdf(0.5)) == 0 and np.ndim(dist.cdf(0.5)) == 0
    assert dist.logpdf(np.zeros((2, 3, 4))).shape == (2, 3, 4)
    assert dist.ppf(np.full((5, 1), 0.5)).shape == (5, 1)
    assert dist.sample(np.random.default_rng(0), (3, 2)).shape == (3, 2)


@pytest.mark.parametrize("rng", [None, 42, np.random.RandomState(0)])
def test_sample_requires_a_generator(rng):
    with pytest.raises(TypeError, match="numpy.random.Generator"):
        Normal(0.0, 1.0).sample(rng, 3)


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: Uniform(1.0, 1.0), "lower = 1.0 >= upper = 1.0"),
        (lambda: Uniform(-1e308, 1e308), "width must be a finite number"),
        (lambda: Normal(0.0, 0.0), "sigma = 0.0: must be > 0"),
        (lambda: Normal(np.nan, 1.0), "must be a finite number"),
        (lambda: Normal("1", 1.0), "must be a real number"),
        (lambda: LogNormal(-1.0, 1.0), "median = -1.0: must be > 0"),
        (lambda: TruncNormal(0.0, 1.0, 2.0, 1.0), "need lower < upper"),
        (lambda: TruncNormal(0.0, 1.0, 1e200, 2e200), "no representable probability"),
        (lambda: HalfNormal(-1.0), "sigma = -1.0: must be > 0"),
        (lambda: StudentT(0.0, 0.0, 1.0), "nu = 0.0: must be > 0"),
        (lambda: Affine(Normal(0.0, 1.0), 0.0), "scale = 0.0"),
        (lambda: Affine(Fixed(1.0), 2.0), "use affine()"),
    ],
)
def test_impossible_parameters_are_refused(make, message):
    with pytest.raises(PriorError, match=message.replace("(", r"\(").replace(")", r"\)")):
        make()


# --------------------------------------------------------------------------------------
# logpdf never NaN, never raises (hypothesis)
# --------------------------------------------------------------------------------------

any_floats = st.floats(allow_nan=True, allow_infinity=True, width=64)
float_arrays = hnp.arrays(np.float64, hnp.array_shapes(max_dims=3, max_side=5), elements=any_floats)
finite = st.floats(-1e6, 1e6, allow_nan=False)
positive = st.floats(1e-6, 1e6, allow_nan=False)


@st.composite
def registry_distributions(draw):
    kind = draw(st.sampled_from(sorted(DISTRIBUTIONS)))
    try:
        if kind == "uniform":
            a, b = sorted(draw(st.lists(finite, min_size=2, max_size=2, unique=True)))
            dist = Uniform(a, b)
        elif kind == "normal":
            dist = Normal(draw(finite), draw(positive))
        elif kind == "lognormal":
            dist = LogNormal(draw(positive), draw(st.floats(1e-3, 10.0)))
        elif kind == "truncnormal":
            a, b = sorted(draw(st.lists(finite, min_size=2, max_size=2, unique=True)))
            lower = draw(st.sampled_from([a, -math.inf]))
            dist = TruncNormal(draw(finite), draw(positive), lower, b)
        elif kind == "halfnormal":
            dist = HalfNormal(draw(positive))
        elif kind == "student_t":
            dist = StudentT(draw(st.floats(1e-2, 1e3)), draw(finite), draw(positive))
        else:
            dist = Fixed(draw(finite))
    except PriorError:
        # A random draw may land on impossible parameters (refused, by design).
        dist = Normal(0.0, 1.0)
    if draw(st.booleans()) and not isinstance(dist, Fixed):
        dist = Affine(dist, draw(st.sampled_from([2.0, -2.0, 0.5, -1e-3])))
    return dist


@settings(max_examples=300, deadline=None, database=None)
@given(dist=registry_distributions(), x=float_arrays)
def test_logpdf_is_minus_inf_never_nan(dist, x):
    logp = np.asarray(dist.logpdf(x))
    assert logp.shape == x.shape
    assert not np.isnan(logp).any()
    assert np.all(logp < np.inf)
    assert np.all(logp[~np.isfinite(x)] == -np.inf)
    lo, hi = dist.support
    with np.errstate(invalid="ignore"):
        outside = (x < lo) | (x > hi)
    assert np.all(logp[outside] == -np.inf)
    cdf = np.asarray(dist.cdf(x))
    assert np.all(np.isnan(cdf) == np.isnan(x))
    assert np.all((cdf[~np.isnan(x)] >= 0.0) & (cdf[~np.isnan(x)] <= 1.0))


@settings(max_examples=100, deadline=None, database=None)
@given(x=any_floats)
def test_logpdf_of_any_scalar_float(x):
    for name in CONTINUOUS:
        value = CASES[name][0].logpdf(x)
        assert not np.isnan(value)
        if not math.isfinite(x):
            assert value == -np.inf


# --------------------------------------------------------------------------------------
# The eq. 15 transform: C10 -> C1 = 2 C10, C01 -> C2 = -2 C01
# --------------------------------------------------------------------------------------


def test_affine_density_is_the_change_of_variables():
    c10 = Normal(70.25e3, 14.05e3)
    c1 = Affine(c10, 2.0)
    x = np.linspace(50e3, 250e3, 11)
    np.testing.assert_allclose(c1.logpdf(x), c10.logpdf(x / 2.0) - math.log(2.0), rtol=1e-12)
    c01 = LogNormal(39.53e3, 0.3)
    c2 = Affine(c01, -2.0)
    x = np.linspace(-200e3, -10e3, 11)
    np.testing.assert_allclose(c2.logpdf(x), c01.logpdf(-x / 2.0) - math.log(2.0), rtol=1e-12)
    assert np.all(c2.logpdf([0.0, 1e3]) == -np.inf)
    assert c2.support == (-math.inf, 0.0)


def test_affine_cdf_and_ppf_for_a_negative_scale():
    c01 = LogNormal(39.53e3, 0.3)
    c2 = Affine(c01, -2.0)
    x = np.linspace(-200e3, -10e3, 11)
    # P(C2 <= x) = P(-2 C01 <= x) = P(C01 >= -x / 2).
    np.testing.assert_allclose(c2.cdf(x), 1.0 - c01.cdf(-x / 2.0), rtol=1e-12)
    u = np.linspace(0.01, 0.99, 9)
    np.testing.assert_allclose(c2.ppf(u), -2.0 * c01.ppf(1.0 - u), rtol=1e-12)
    assert np.all(np.diff(c2.cdf(x)) > 0)
    assert np.all(np.diff(c2.ppf(u)) > 0)
    assert c2.mean == pytest.approx(-2.0 * c01.mean) and c2.var == pytest.approx(4.0 * c01.var)


def test_affine_samples_are_the_scaled_base_samples():
    c01 = LogNormal(39.53e3, 0.3)
    base = c01.sample(np.random.default_rng(7), 1000)
    scaled = Affine(c01, -2.0).sample(np.random.default_rng(7), 1000)
    np.testing.assert_array_equal(scaled, -2.0 * base)
    # And the empirical cdf of the samples matches the transformed cdf (binomial error).
    n = 100_000
    samples = Affine(c01, -2.0).sample(np.random.default_rng(8), n)
    for x in (-120e3, -79.06e3, -50e3):
        p = float(Affine(c01, -2.0).cdf(x))
        assert abs(np.mean(samples <= x) - p) <= 5.0 * math.sqrt(p * (1.0 - p) / n)


def test_affine_of_fixed_is_fixed():
    assert affine(Fixed(39.53e3), -2.0) == Fixed(-79.06e3)
    with pytest.raises(PriorError, match="scale = 0.0"):
        affine(Fixed(1.0), 0.0)


def test_c10_and_c01_tables_become_c1_and_c2():
    prior = load_prior("paper-fe")
    c1, c2 = prior.marginal("C1"), prior.marginal("C2")
    assert isinstance(c1, Affine) and c1.scale == 2.0
    assert isinstance(c2, Affine) and c2.scale == -2.0
    assert c1.mean == pytest.approx(140.5e3, rel=1e-12)
    assert c2.mean == pytest.approx(-79.06e3, rel=1e-12)
    assert c1.mean - c2.mean == pytest.approx(219.56e3, rel=1e-12)  # docs/paper.md §7
    # The marginals of the tables as written come back through the aliases.
    x = np.linspace(30e3, 110e3, 9)
    np.testing.assert_allclose(
        prior.marginal("C10").logpdf(x), Normal(70.25e3, 14.05e3).logpdf(x), rtol=1e-12
    )
    np.testing.assert_allclose(
        prior.marginal("C01").cdf(x / 2), Normal(39.53e3, 7.906e3).cdf(x / 2), rtol=1e-12
    )
    entry = prior.to_dict()["parameters"]["C2"]
    assert entry["table"] == "C01" and entry["transform"] == "C2 = -2 * C01"
    assert entry["parameters"] == {"mu": 39.53, "sigma": 7.906}
    assert entry["parameters_si"] == {"mu": 39530.0, "sigma": 7906.0}


# --------------------------------------------------------------------------------------
# Shipped prior files
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", SHIPPED_PRIORS)
def test_shipped_prior_loads_and_its_samples_have_finite_log_prob(name):
    prior = load_prior(name)
    assert prior.names == PARAMETERS  # all six noise parameters are shipped
    assert prior.source == str(PRIORS_DIR / f"{name}.toml")
    samples = prior.sample(np.random.default_rng(3), 4000)
    assert set(samples) == set(prior.names)
    assert all(v.shape == (4000,) for v in samples.values())
    assert np.all(np.isfinite(prior.log_prob(samples)))
    assert np.all(samples["C1"] - samples["C2"] > 0)
    for p in POSITIVE_PARAMETERS:
        assert np.all(samples[p] > 0)
    json.dumps(prior.to_dict(), allow_nan=False)


@pytest.mark.parametrize("name", SHIPPED_PRIORS)
def test_shipped_file_states_units_rationale_and_source(name):
    path = PRIORS_DIR / f"{name}.toml"
    raw = path.read_bytes()
    document = tomllib.loads(raw.decode())
    tables = {k: v for k, v in document.items() if isinstance(v, dict)}
    assert tables
    for table, body in tables.items():
        assert body.get("unit"), (name, table)
        assert body.get("rationale"), (name, table)
        assert body.get("source"), (name, table)
    assert "#" in raw.decode()  # commented
    prior = load_prior(path)
    assert prior.sha256 == hashlib.sha256(raw).hexdigest()
    assert prior.metadata["title"] == name
    by_name = load_prior(name)
    assert by_name.sha256 == prior.sha256 and by_name.to_dict() == prior.to_dict()


#: scipy.stats distributions of the registry's parameters (SI), written here from
#: scipy's own parameterisations.
_SCIPY = {
    "uniform": lambda lower, upper: stats.uniform(lower, upper - lower),
    "normal": lambda mu, sigma: stats.norm(mu, sigma),
    "lognormal": lambda median, sigma: stats.lognorm(sigma, scale=median),
    "truncnormal": lambda mu, sigma, lower, upper: stats.truncnorm(
        (lower - mu) / sigma, (upper - mu) / sigma, loc=mu, scale=sigma
    ),
    "halfnormal": lambda sigma: stats.halfnorm(scale=sigma),
    "student_t": lambda nu, mu, sigma: stats.t(nu, mu, sigma),
}


def _scipy_log_prior(prior, values):
    """Sum over the free parameters of scipy.stats' logpdf, and each term's magnitude."""
    total = magnitude = 0.0
    for name in prior.free_names:
        dist, scale = prior.parameters[name], 1.0
        if isinstance(dist, Affine):
            dist, scale = dist.base, dist.scale
        frozen = _SCIPY[dist.kind](**dist.parameters())
        term = frozen.logpdf(values[name] / scale) - math.log(abs(scale))
        total, magnitude = total + term, magnitude + np.abs(term)
    return total, magnitude


@pytest.mark.parametrize("name", SHIPPED_PRIORS)
def test_shipped_prior_log_density_is_scipys(name):
    """The shipped files' joint log density is the sum of scipy.stats' marginal logpdfs.

    Tolerance: each marginal is a few correctly rounded operations on both sides, in
    different orders (log sigma and log(2 pi) / 2 added first or last, log x - log
    median against log(x / median), the affine marginals' -log|scale| added once), and
    the joint prior sums the ten of them in another order; each step rounds by half an
    ulp of its partial result, so the two sums differ by a few eps (2.2e-16) times the
    sum of the terms' magnitudes (the largest difference seen: 3.5e-16 of it). 1e-13 of
    it leaves room for another libm or scipy version; a wrong constant or term moves
    the sum by >= 1e-3.
    """
    prior = load_prior(name)
    values = prior.sample(np.random.default_rng(21), 3000)
    expected, magnitude = _scipy_log_prior(prior, values)
    got = prior.log_prob(values)
    assert np.all(np.isfinite(got))
    assert np.all(np.abs(got - expected) <= 1e-13 * magnitude)
    columns = np.stack([values[n] for n in prior.names], axis=-1)
    np.testing.assert_array_equal(prior.log_density(columns), got)
    # Outside the prior: mu0 = C1 - C2 <= 0, a non-positive scale, a NaN.
    swapped = {**values, "C1": values["C2"], "C2": values["C1"]}
    assert np.all(prior.log_prob(swapped) == -np.inf)
    assert np.all(prior.log_prob({**values, "q": -values["q"]}) == -np.inf)
    assert np.all(prior.log_prob({**values, "sigma_F": np.full(3000, np.nan)}) == -np.inf)


def test_pdms_literature_implied_mu0_matches_its_comment():
    # The file states mu0 = 2 (C10 + C01) has median 484 kPa (E = 3 mu0 in 0.57-3.7 MPa).
    prior = load_prior("pdms-literature")
    n = 40_000
    s = prior.sample(np.random.default_rng(11), n)
    mu0 = s["C1"] - s["C2"]
    # Median standard error of a near-log-normal with log-sd 0.477: sqrt(pi/2) 0.477 / sqrt(n).
    se = math.sqrt(math.pi / 2.0) * 0.477 / math.sqrt(n)
    assert abs(math.log(np.median(mu0) / 484e3)) <= 5 * se
    assert "only known through the prior" in prior.entries["C1"].rationale


def test_weakly_informative_constraint_probability_is_one_half():
    prior = load_prior("weakly-informative")
    # Two identical zero-centred normals: P(C1 > C2) = 1/2 exactly.
    assert prior.constraint_probability == pytest.approx(0.5, abs=1e-9)


@pytest.mark.parametrize(
    ("mu1", "s1", "mu2", "s2"),
    [
        (0.0, 1e6, 0.0, 1e6),  # weakly-informative, SI
        (50e3, 60e3, 30e3, 20e3),
        (140.5e3, 40e3, -79.06e3, 30e3),
        (-1e5, 1e5, -2e5, 3e4),
        (1.0, 2.0, -0.5, 0.3),
        (0.0, 1.0, 2.0, 1.0),
    ],
)
def test_two_normals_constraint_probability_is_the_closed_form_and_the_quadrature(
    monkeypatch, mu1, s1, mu2, s2
):
    calls = []
    quad = integrate.quad
    monkeypatch.setattr(integrate, "quad", lambda *a, **k: calls.append(1) or quad(*a, **k))
    base = load_prior("weakly-informative").parameters
    normals = Prior("normals", {**base, "C1": Normal(mu1, s1), "C2": Normal(mu2, s2)})
    closed = normals.constraint_probability
    assert calls == []  # Phi((mu1 - mu2) / hypot(s1, s2)), no quadrature
    # The same two normals as a prior file's C10 and C01 tables (C1 = 2 C10, C2 = -2 C01):
    # affine marginals, so the quadrature.
    c1, c2 = Affine(Normal(mu1 / 2, s1 / 2), 2.0), Affine(Normal(-mu2 / 2, s2 / 2), -2.0)
    quadrature = Prior("affine", {**base, "C1": c1, "C2": c2}).constraint_probability
    assert calls
    assert closed == pytest.approx(quadrature, abs=1e-12, rel=0)
    x = (mu1 - mu2) / math.hypot(s1, s2)
    assert closed == pytest.approx(stats.norm.cdf(x), rel=1e-15, abs=0)


def test_constraint_probability_matches_monte_carlo():
    text = _minimal(
        c1='distribution = "normal"\nmu = 50\nsigma = 60\nunit = "kPa"',
        c2='distribution = "lognormal"\nmedian = 30\nsigma = 0.5\nunit = "kPa"',
    )
    prior = prior_from_toml(text)
    n = 200_000
    rng = np.random.default_rng(5)
    c1 = prior.parameters["C1"].sample(rng, n)
    c2 = prior.parameters["C2"].sample(rng, n)
    p = prior.constraint_probability
    assert abs(np.mean(c1 > c2) - p) <= 5.0 * math.sqrt(p * (1.0 - p) / n)


def test_sample_respects_mu0_and_matches_the_truncated_marginal():
    prior = load_prior("weakly-informative")
    s = prior.sample(np.random.default_rng(4), 50_000)
    assert np.all(s["C1"] > s["C2"])
    # Restricted to C1 > C2 with two iid N(0, s^2): E[C1] = s / sqrt(pi).
    sd = 1e6
    expected = sd / math.sqrt(math.pi)
    var = sd**2 * (1.0 - 1.0 / math.pi)  # Var(max of two iid normals)
    assert abs(s["C1"].mean() - expected) <= 5.0 * math.sqrt(var / 50_000)


def test_sample_is_reproducible_and_includes_fixed_values():
    text = _minimal(q='fixed = 0.25\nunit = "1"')
    prior = prior_from_toml(text)
    a = prior.sample(np.random.default_rng(9), 100)
    b = prior.sample(np.random.default_rng(9), 100)
    for name in prior.names:
        np.testing.assert_array_equal(a[name], b[name])
    np.testing.assert_array_equal(a["q"], np.full(100, 0.25))
    assert prior.free_names == ("C1", "C2", "gamma")
    assert prior.fixed_values == {"q": 0.25}
    assert prior.sample(np.random.default_rng(9), 0)["C1"].shape == (0,)


def test_sample_refuses_a_hopeless_acceptance(monkeypatch):
    prior = load_prior("paper-fe")
    monkeypatch.setattr(
        Prior, "admissible", lambda self, values: np.zeros(len(next(iter(values.values()))), bool)
    )
    with pytest.raises(PriorError, match="hopeless"):
        prior.sample(np.random.default_rng(0), 10)


# --------------------------------------------------------------------------------------
# log_prob
# --------------------------------------------------------------------------------------


def test_log_prob_is_the_sum_of_marginals_inside_the_constraint():
    prior = load_prior("paper-fe")
    values = {"C1": np.array([140e3, 100e3]), "C2": np.array([-80e3, 120e3]), "q": 0.3}
    logp = prior.log_prob(values)
    expected = (
        prior.marginal("C1").logpdf(140e3)
        + prior.marginal("C2").logpdf(-80e3)
        + prior.marginal("q").logpdf(0.3)
    )
    assert logp[0] == pytest.approx(expected, rel=1e-12)
    assert logp[1] == -np.inf  # mu0 = -20 kPa


def test_log_prob_broadcasts_and_is_never_nan():
    prior = load_prior("weakly-informative")
    logp = prior.log_prob({"C1": np.full((3, 1), 1e5), "C2": np.zeros(4), "gamma": 0.0})
    assert logp.shape == (3, 4) and np.all(np.isfinite(logp))
    bad = prior.log_prob(
        {
            "C1": np.array([np.nan, 1e5, 1e5, 1e5, 1e5, np.inf]),
            "C2": np.array([0.0, np.nan, 0.0, 0.0, 0.0, 0.0]),
            "q": np.array([1.0, 1.0, -1.0, 0.0, np.inf, 1.0]),
        }
    )
    assert np.all(bad == -np.inf)
    assert prior.log_prob({}) == 0.0
    assert prior.log_prob({"sigma_F": 0.0}) == -np.inf  # positive, though halfnormal(0) > 0


def test_log_prob_uses_fixed_values_in_the_constraint():
    text = _minimal(c1='fixed = 100\nunit = "kPa"')
    prior = prior_from_toml(text)
    assert prior.free_names == ("C2", "q", "gamma")
    assert prior.log_prob({"C2": 150e3}) == -np.inf
    assert np.isfinite(prior.log_prob({"C2": 50e3}))
    assert prior.log_prob({"C1": 99e3}) == -np.inf  # not the fixed value
    assert prior.log_prob({"C1": 100e3}) == 0.0


def test_log_prob_refuses_unknown_names_and_shapes():
    prior = load_prior("paper-fe")
    with pytest.raises(PriorError, match=r"\['mu0'\].*does not define"):
        prior.log_prob({"mu0": 1.0})
    with pytest.raises(PriorError, match="do not broadcast"):
        prior.log_prob({"C1": np.zeros(3), "C2": np.zeros(4)})


def test_require_names_the_file_and_the_missing_table(tmp_path):
    path = tmp_path / "no-noise.toml"
    path.write_text(_minimal())
    prior = load_prior(path)
    prior.require(["C1", "q"], "force likelihood")
    with pytest.raises(PriorError) as err:
        prior.require(["sigma_F", "nu_F"], "student-t force likelihood")
    message = str(err.value)
    assert str(path) in message and "[sigma_F], [nu_F]" in message
    assert "student-t force likelihood" in message
    with pytest.raises(PriorError, match="unknown parameter"):
        prior.require(["sigma"], "x")


def test_marginal_of_unknown_parameter():
    with pytest.raises(PriorError, match="no parameter 'mu0'"):
        load_prior("paper-fe").marginal("mu0")


def test_direct_construction_is_validated():
    with pytest.raises(PriorError, match=r"missing required parameter table \[q\]"):
        Prior(
            source="direct",
            parameters={"C1": Normal(1e5, 1e4), "C2": Normal(0, 1e4), "gamma": Normal(0, 1)},
        )
    prior = Prior(
        source="direct",
        parameters={
            "gamma": Normal(0, 1),
            "q": HalfNormal(1),
            "C2": Fixed(-1e4),
            "C1": Normal(1e5, 1e4),
        },
    )
    assert prior.names == ("C1", "C2", "q", "gamma")
    assert prior.to_dict()["parameters"]["C1"]["parameters_si"] == {"mu": 1e5, "sigma": 1e4}


# --------------------------------------------------------------------------------------
# The file format: units and refusals
# --------------------------------------------------------------------------------------

C1 = 'distribution = "normal"\nmu = 140.5\nsigma = 40\nunit = "kPa"'
C2 = 'distribution = "normal"\nmu = -79\nsigma = 40\nunit = "kPa"'
Q = 'distribution = "lognormal"\nmedian = 0.25\nsigma = 1\nunit = "1"'
GAMMA = 'distribution = "normal"\nmu = -0.27\nsigma = 0.5\nunit = "1"'


def _minimal(*, c1=C1, c2=C2, q=Q, gamma=GAMMA, c1_name="C1", c2_name="C2", extra="", top=""):
    # ``top`` holds top-level keys: in TOML a key after a table header belongs to the table.
    parts = []
    for name, body in ((c1_name, c1), (c2_name, c2), ("q", q), ("gamma", gamma)):
        if body is not None:
            parts.append(f"[{name}]\n{body}\n")
    return 'title = "test"\n' + top + "\n".join(parts) + extra


def test_units_are_converted_to_si():
    text = _minimal(
        c1='distribution = "normal"\nmu = 0.1405\nsigma = 0.04\nunit = "MPa"',
        c2='distribution = "uniform"\nlower = -100000\nupper = 0\nunit = "Pa"',
        extra=(
            '[sigma_F]\ndistribution = "halfnormal"\nsigma = 500\nunit = "mN"\n'
            '[sigma_dC]\ndistribution = "truncnormal"\nmu = 0.5\nsigma = 0.2\nlower = 0\n'
            'unit = "fF"\n'
            '[nu_F]\ndistribution = "lognormal"\nmedian = 10\nsigma = 0.8\nunit = "1"\n'
            '[sigma_dC_rel]\nfixed = 0.05\nunit = "1"\n'
        ),
    )
    prior = prior_from_toml(text, source="units.toml")
    assert prior.marginal("C1") == Normal(140.5e3, 40e3)
    assert prior.marginal("C2") == Uniform(-1e5, 0.0)
    assert prior.marginal("sigma_F") == HalfNormal(0.5)
    sigma_dC = prior.marginal("sigma_dC")
    assert isinstance(sigma_dC, TruncNormal)
    assert (sigma_dC.mu, sigma_dC.sigma) == pytest.approx((0.5e-15, 0.2e-15), rel=1e-15)
    assert (sigma_dC.lower, sigma_dC.upper) == (0.0, math.inf)
    assert prior.marginal("nu_F") == LogNormal(10.0, 0.8)  # log-sd is not scaled
    assert prior.fixed_values == {"sigma_dC_rel": 0.05}
    entry = prior.to_dict()["parameters"]["sigma_dC"]
    assert entry["parameters"] == {"mu": 0.5, "sigma": 0.2, "lower": 0.0}
    assert entry["parameters_si"]["mu"] == pytest.approx(0.5e-15)


def test_student_t_nu_is_not_scaled_and_c10_c01_tables_are_accepted():
    text = _minimal(
        c1_name="C10",
        c1='distribution = "student_t"\nnu = 4\nmu = 70\nsigma = 10\nunit = "kPa"',
        c2_name="C01",
        c2='distribution = "fixed"\nvalue = 40\nunit = "kPa"',
    )
    prior = prior_from_toml(text)
    assert prior.marginal("C1") == Affine(StudentT(4.0, 70e3, 10e3), 2.0)
    assert prior.fixed_values == {"C2": -80e3}


def test_metadata_and_canonical_order():
    text = (
        'description = "d"\n[gamma]\n'
        + GAMMA
        + "\n[q]\n"
        + Q
        + "\n[C2]\n"
        + C2
        + "\n[C1]\n"
        + C1
        + "\n"
    )
    prior = prior_from_toml(text)
    assert prior.names == ("C1", "C2", "q", "gamma")
    assert dict(prior.metadata) == {"description": "d"}


REFUSALS = {
    "unknown top-level key": (
        _minimal(top="foo = 1\n"),
        ["unknown key(s) ['foo']", "allowed", "'title'", "'C10'"],
    ),
    "unknown parameter": (
        _minimal(extra='\n[mu0]\nfixed = 1\nunit = "Pa"\n'),
        ["unknown parameter table [mu0]", "allowed", "C10"],
    ),
    "parameter not a table": (
        _minimal(q=None, top="q = 0.25\n"),
        ["q = 0.25", "must be a table [q]"],
    ),
    "unknown key in table": (
        _minimal(c1=C1 + "\nmean = 3"),
        ["[C1] unknown key(s) ['mean']", "allowed", "'sigma'"],
    ),
    "unknown distribution": (
        _minimal(gamma='distribution = "cauchy"\nunit = "1"'),
        ["gamma.distribution = 'cauchy'", "must be one of", "'student_t'", "'truncnormal'"],
    ),
    "no distribution": (_minimal(gamma='unit = "1"'), ["[gamma] needs distribution"]),
    "fixed and distribution": (_minimal(gamma=GAMMA + "\nfixed = 0"), ["[gamma] has both"]),
    "missing distribution parameter": (
        _minimal(c1='distribution = "normal"\nmu = 1\nunit = "kPa"'),
        ["[C1] distribution 'normal' needs", "missing: ['sigma']"],
    ),
    "truncnormal without bounds": (
        _minimal(gamma='distribution = "truncnormal"\nmu = 0\nsigma = 1\nunit = "1"'),
        ["[gamma] distribution 'truncnormal' needs at least one of ['lower', 'upper']"],
    ),
    "string for number": (
        _minimal(c1=C1.replace("sigma = 40", 'sigma = "40"')),
        ["C1.sigma = '40': must be a number"],
    ),
    "bool for number": (
        _minimal(c1=C1.replace("mu = 140.5", "mu = true")),
        ["C1.mu = True: must be a number"],
    ),
    "nan": (
        _minimal(c1=C1.replace("mu = 140.5", "mu = nan")),
        ["C1.mu = nan: must be finite"],
    ),
    "inf": (
        _minimal(c1=C1.replace("sigma = 40", "sigma = inf")),
        ["C1.sigma = inf: must be finite"],
    ),
    "huge integer": (
        _minimal(c1=C1.replace("mu = 140.5", "mu = " + "9" * 400)),
        ["C1.mu = an integer of 1329 bits", "a TOML integer must lie in", "(64 bits)"],
    ),
    "overflow in SI": (
        _minimal(c1=C1.replace("mu = 140.5", "mu = 1e306").replace('"kPa"', '"MPa"')),
        ["C1.mu = 1e+306 MPa overflows"],
    ),
    "lower >= upper": (
        _minimal(gamma='distribution = "uniform"\nlower = 2\nupper = 1\nunit = "1"'),
        ["[gamma] uniform: lower = 2.0 >= upper = 1.0"],
    ),
    "sigma <= 0": (
        _minimal(c1=C1.replace("sigma = 40", "sigma = 0")),
        ["[C1] normal: sigma = 0.0: must be > 0"],
    ),
    "negative sigma": (
        _minimal(q='distribution = "halfnormal"\nsigma = -1\nunit = "1"'),
        ["[q] halfnormal: sigma = -1.0: must be > 0"],
    ),
    "nu <= 0": (
        _minimal(gamma='distribution = "student_t"\nnu = 0\nmu = 0\nsigma = 1\nunit = "1"'),
        ["[gamma] student_t: nu = 0.0: must be > 0"],
    ),
    "unknown unit": (
        _minimal(c1=C1.replace('"kPa"', '"GPa"')),
        ["C1.unit = 'GPa'", "must be one of ['MPa', 'Pa', 'kPa']"],
    ),
    "unit for wrong parameter": (
        _minimal(gamma=GAMMA.replace('"1"', '"fF"')),
        ["gamma.unit = 'fF'", "must be one of ['1']"],
    ),
    "unit not a string": (
        _minimal(q=Q.replace('"1"', "1")),
        ["q.unit = 1: must be a non-empty string"],
    ),
    "missing unit": (
        _minimal(gamma='distribution = "normal"\nmu = 0\nsigma = 1'),
        ["[gamma] has no unit", "['1']"],
    ),
    "both C1 and C10": (_minimal(extra="\n[C10]\n" + C1 + "\n"), ["both [C1] and [C10]"]),
    "both C2 and C01": (_minimal(extra="\n[C01]\n" + C1 + "\n"), ["both [C2] and [C01]"]),
    "missing q": (_minimal(q=None), ["missing required parameter table [q]"]),
    "missing C1": (_minimal(c1=None), ["missing required parameter table [C1] (or [C10])"]),
    "missing C01": (
        _minimal(c2=None, c1_name="C10"),
        ["missing required parameter table [C2] (or [C01])"],
    ),
    "q may be negative": (
        _minimal(q='distribution = "normal"\nmu = 1\nsigma = 1\nunit = "1"'),
        ["[q] distribution normal(", "includes q <= 0", "lognormal"],
    ),
    "q uniform below 0": (
        _minimal(q='distribution = "uniform"\nlower = -1\nupper = 1\nunit = "1"'),
        ["[q]", "includes q <= 0"],
    ),
    "q truncnormal below 0": (
        _minimal(q='distribution = "truncnormal"\nmu = 1\nsigma = 1\nlower = -0.1\nunit = "1"'),
        ["[q]", "includes q <= 0"],
    ),
    "q fixed at 0": (_minimal(q='fixed = 0\nunit = "1"'), ["[q] fixed = 0.0: q must be > 0"]),
    "sigma_F student_t": (
        _minimal(
            extra='\n[sigma_F]\ndistribution = "student_t"\nnu = 3\nmu = 0\nsigma = 1\nunit = "N"\n'
        ),
        ["[sigma_F]", "includes sigma_F <= 0"],
    ),
    "nu_dC normal": (
        _minimal(extra='\n[nu_dC]\ndistribution = "normal"\nmu = 10\nsigma = 1\nunit = "1"\n'),
        ["[nu_dC]", "includes nu_dC <= 0"],
    ),
    "hopeless mu0": (
        _minimal(
            c1='distribution = "normal"\nmu = 0\nsigma = 1\nunit = "kPa"',
            c2='distribution = "normal"\nmu = 10\nsigma = 1\nunit = "kPa"',
        ),
        ["[C1]", "[C2]", "P(mu0 = C1 - C2 > 0)", "< 0.0001"],
    ),
    "title not a string": (
        _minimal().replace('title = "test"', "title = 3"),
        ["title = 3: must be a non-empty string"],
    ),
    "rationale not a string": (
        _minimal(gamma=GAMMA + "\nrationale = [1]"),
        ["gamma.rationale = [1]: must be a non-empty string"],
    ),
    "invalid TOML": ("[C1\nmu = ", ["invalid TOML"]),
}


@pytest.mark.parametrize("case", list(REFUSALS))
def test_refusals_name_the_file_and_the_key(case, tmp_path):
    text, expected = REFUSALS[case]
    path = tmp_path / "prior.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(PriorError) as err:
        load_prior(path)
    message = str(err.value)
    assert message.startswith(str(path) + ":"), message
    for fragment in expected:
        assert fragment in message, (fragment, message)
    assert isinstance(err.value, ValueError)


def test_minimal_file_is_valid(tmp_path):
    # The refusal cases above are variations of a prior that loads.
    path = tmp_path / "ok.toml"
    path.write_text(_minimal(), encoding="utf-8")
    assert load_prior(path).names == ("C1", "C2", "q", "gamma")


def test_missing_file_and_unreadable_inputs(tmp_path):
    missing = tmp_path / "nope.toml"
    with pytest.raises(PriorError) as err:
        load_prior(missing)
    assert str(missing) in str(err.value) and "prior file not found" in str(err.value)
    assert "weakly-informative" in str(err.value)
    with pytest.raises(PriorError, match="is a directory"):
        load_prior(tmp_path)
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(PriorError, match="not UTF-8"):
        load_prior(binary)
    with pytest.raises(PriorError, match="prior file not found"):
        load_prior("paper_fe")  # a near miss of a shipped name is just a missing path


def test_prior_from_mapping_validates_like_a_file():
    with pytest.raises(PriorError, match=r"^cfg: \[C1\] normal: sigma = -1.0"):
        prior_from_mapping(
            {"C1": {"distribution": "normal", "mu": 1, "sigma": -1, "unit": "kPa"}},
            source="cfg",
        )
    document = tomllib.loads(_minimal())
    assert prior_from_mapping(document).names == ("C1", "C2", "q", "gamma")


# --------------------------------------------------------------------------------------
# Random TOML-ish text never raises anything but PriorError
# --------------------------------------------------------------------------------------

_KEYS = [
    "distribution",
    "unit",
    "mu",
    "sigma",
    "lower",
    "upper",
    "median",
    "nu",
    "value",
    "fixed",
    "rationale",
    "source",
    "title",
    "description",
    "foo",
]
_TABLES = [*PARAMETERS, "C10", "C01", "mu0", "C1.sub", "q.x.y"]
_VALUES = st.one_of(
    st.sampled_from(
        [
            '"normal"',
            '"uniform"',
            '"lognormal"',
            '"truncnormal"',
            '"halfnormal"',
            '"student_t"',
            '"fixed"',
            '"cauchy"',
            '"kPa"',
            '"Pa"',
            '"MPa"',
            '"1"',
            '"N"',
            '"mN"',
            '"fF"',
            '"pF"',
            '"F"',
            '"GPa"',
            "nan",
            "inf",
            "-inf",
            "true",
            "false",
            "[1, 2]",
            "{a = 1}",
            "1979-05-27",
            "1e308",
            "-1e308",
            "5e-324",
            "0",
            "-0.0",
            "9" * 30,
            '[[1], ["a"]]',
            '""',
        ]
    ),
    st.floats(allow_nan=False, allow_infinity=False).map(repr),
    st.integers(-(10**20), 10**20).map(str),
)


@st.composite
def tomlish(draw):
    lines = []
    for _ in range(draw(st.integers(0, 14))):
        choice = draw(st.integers(0, 9))
        if choice == 0:
            lines.append(f"[{draw(st.sampled_from(_TABLES))}]")
        elif choice == 1:
            lines.append(draw(st.text(max_size=20)))
        else:
            lines.append(f"{draw(st.sampled_from(_KEYS))} = {draw(_VALUES)}")
    return "\n".join(lines)


def _plausible_base():
    return _minimal(extra='\n[sigma_F]\ndistribution = "halfnormal"\nsigma = 0.5\nunit = "N"\n')


@settings(
    max_examples=400, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow]
)
@given(
    text=st.one_of(
        tomlish(), st.text(max_size=200), tomlish().map(lambda t: _plausible_base() + "\n" + t)
    )
)
def test_random_tomlish_text_raises_only_prior_error(text):
    try:
        prior = prior_from_toml(text, source="fuzz.toml")
    except PriorError as err:
        assert str(err).startswith("fuzz.toml: ")
        return
    # Whatever loads must be usable.
    samples = prior.sample(np.random.default_rng(0), 5)
    assert not np.isnan(prior.log_prob(samples)).any()
    assert prior.constraint_probability >= MIN_CONSTRAINT_PROBABILITY
