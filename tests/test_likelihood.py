"""Measurement models: densities against scipy.stats, parsing and refusals."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from bayes_tactile.inference.likelihood import (
    DEFAULT_LIKELIHOOD,
    LikelihoodError,
    likelihood_from_mapping,
)
from bayes_tactile.inference.noise import FAMILIES, NOISE_KINDS, NoiseModel


def log_density(y, mean, family, noise, sigma, nu=None):
    return NoiseModel(family=family, noise=noise).log_density(y, mean, sigma, nu)


Y = np.array([0.9, 1.7, 1.6, 3.4, 4.3])
MEAN = np.array([[0.91, 1.63, 2.37, 3.12, 3.90], [1.0, 2.0, 3.0, 4.0, 5.0]])


def test_normal_absolute_equals_scipy():
    sigma = np.array([[0.3], [0.5]])
    expected = stats.norm(MEAN, sigma).logpdf(Y)
    np.testing.assert_allclose(
        log_density(Y, MEAN, "normal", "absolute", sigma), expected, rtol=1e-13
    )


def test_student_t_proportional_equals_scipy():
    sigma = np.array([[0.1], [0.2]])
    nu = np.array([[4.0], [2.5]])
    expected = stats.t(nu, loc=MEAN, scale=sigma * np.abs(MEAN)).logpdf(Y)
    got = log_density(Y, MEAN, "student_t", "proportional", sigma, nu)
    np.testing.assert_allclose(got, expected, rtol=1e-12)


def test_student_t_normaliser_is_scipys_at_large_nu():
    """The noise's Student-t normaliser, fixed and sampled nu, against scipy.stats.t.

    Tolerance: both sides are log(poch(nu / 2, 1 / 2)) - log(pi nu) / 2 and the same
    per-point terms, a handful of correctly rounded operations (rtol 1e-13, as for the
    normal above); a normaliser written as a difference of two gammaln is off by
    4e-10 of |logpdf| ~ 10 at nu = 1e6.
    """
    sigma = np.array([[0.1], [0.2], [0.3]])
    nu = np.array([[1e6], [3e7], [30.0]])
    expected = stats.t(nu, loc=MEAN[:1], scale=sigma).logpdf(Y)
    sampled = log_density(Y, np.repeat(MEAN[:1], 3, axis=0), "student_t", "absolute", sigma, nu)
    np.testing.assert_allclose(sampled, expected, rtol=1e-13)
    fixed = NoiseModel(family="student_t", nu=1e6).prepare(Y)(MEAN[:1], sigma[:1])
    np.testing.assert_allclose(fixed, expected[:1], rtol=1e-13)


@settings(max_examples=200, deadline=None)
@given(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from(["normal", "student_t"]),
    st.sampled_from(["absolute", "proportional"]),
)
def test_never_nan(mean, sigma, nu, family, noise):
    with np.errstate(all="ignore"):
        out = log_density(
            Y, np.full((1, 5), mean), family, noise, np.array([[sigma]]), np.array([[nu]])
        )
    assert not np.any(np.isnan(out))
    assert np.all(np.isfinite(out) | (out == -np.inf))


def test_observation_noise_moments():
    rng = np.random.default_rng(7)
    mean = np.full((200_000, 1), 2.0)
    draws = NoiseModel(noise="proportional").rvs(rng, mean, 0.1)
    # sd of the sample mean 0.2 / sqrt(n); sd of the sample sd ~ 0.2 / sqrt(2 n); 5 sd.
    n = draws.size
    assert abs(draws.mean() - 2.0) < 5 * 0.2 / np.sqrt(n)
    assert abs(draws.std() - 0.2) < 5 * 0.2 / np.sqrt(2 * n)


def test_default_is_robust_force_gaussian_capacitance():
    F = DEFAULT_LIKELIHOOD.get("F")
    dC = DEFAULT_LIKELIHOOD.get("dC")
    assert (F.family, F.nu, F.noise, F.sigma) == ("student_t", 4.0, "absolute", None)
    assert (dC.family, dC.noise, dC.sigma) == ("normal", "absolute", None)
    assert DEFAULT_LIKELIHOOD.sampled_parameters() == ("sigma_F", "sigma_dC")


def test_parse_fixed_sigma_units_and_sampled_nu():
    cfg = likelihood_from_mapping(
        {
            "F": {"family": "normal", "sigma": 50, "sigma_unit": "mN"},
            "dC": {"family": "student_t", "nu": "sampled", "noise": "proportional"},
        },
        source="run.toml",
    )
    assert cfg.get("F").sigma == pytest.approx(0.05)
    assert cfg.sampled_parameters() == ("sigma_dC_rel", "nu_dC")


def test_observables_off_only_on_purpose():
    # observables = [] silently fitted the prior; now it needs prior_only.
    with pytest.raises(LikelihoodError, match=r"run.toml: likelihood.observables = \[\]: a run"):
        likelihood_from_mapping({"observables": []}, source="run.toml")
    cfg = likelihood_from_mapping({"observables": [], "prior_only": True}, source="run.toml")
    assert cfg.names() == () and cfg.sampled_parameters() == ()
    with pytest.raises(LikelihoodError, match="prior_only = true with observables"):
        likelihood_from_mapping({"observables": ["F"], "prior_only": True}, source="run.toml")


def test_fixed_sigma_refused_in_the_users_unit():
    table = {"F": {"sigma": -30, "sigma_unit": "mN"}}
    with pytest.raises(LikelihoodError, match=r"likelihood.F.sigma = -30 mN: a fixed noise"):
        likelihood_from_mapping(table, source="run.toml")


@pytest.mark.parametrize(
    "table, fragment",
    [
        ({"G": {}}, "unknown key(s) ['G'] in [likelihood]"),
        ({"F": {"famly": "normal"}}, "unknown key(s) ['famly'] in [likelihood.F]"),
        ({"F": {"family": "cauchy"}}, "allowed: 'normal', 'student_t'"),
        ({"F": {"noise": "relative"}}, "allowed: 'absolute', 'proportional'"),
        ({"F": {"sigma": 0.1}}, "sigma_unit = None"),
        ({"F": {"sigma": -1, "sigma_unit": "N"}}, "must be positive"),
        ({"F": {"sigma": "big"}}, "allowed: 'sampled' or a positive number"),
        ({"F": {"family": "student_t", "nu": -2}}, "Student-t needs nu > 0"),
        ({"F": {"family": "normal", "nu": 3}}, "nu needs 'student_t'"),
        ({"observables": ["F", "X"]}, "a list drawn from"),
        ({"observables": ["F", "F"]}, "repeats"),
    ],
)
def test_refusals_name_file_and_key(table, fragment):
    with pytest.raises(LikelihoodError) as err:
        likelihood_from_mapping(table, source="my-run.toml")
    assert "my-run.toml" in str(err.value)
    assert fragment in str(err.value)


def test_describe_mentions_choices():
    text = NoiseModel("F", family="student_t", nu=4.0).describe()
    assert "Student-t (nu = 4)" in text and "sigma sampled" in text


@pytest.mark.parametrize("kind", ["absolute", "proportional"])
def test_observations_and_means_broadcast_to_a_grid_as_numpy_broadcasts_them(kind):
    # The plan evaluates n observations against m means as an (m, n) grid: y of shape
    # (n,) and means of shape (m, 1). The cached (walkers, n) copy of y must not be
    # taken for that shape (it was, and raised a broadcast error).
    y, mean = np.array([1.0, 2.0, 3.5]), np.array([[1.2], [2.9]])
    got = log_density(y, mean, "normal", kind, 0.3)
    scale = 0.3 if kind == "absolute" else 0.3 * np.abs(mean)
    assert got.shape == (2, 3)
    np.testing.assert_allclose(got, stats.norm.logpdf(y, mean, scale), rtol=1e-13)


# Every family with every kind of scale, at a shape where the tails are heavy.
_FAMILY_CASES = [(family, kind) for family in sorted(FAMILIES) for kind in NOISE_KINDS]


@pytest.mark.parametrize("family, kind", _FAMILY_CASES)
def test_each_family_density_integrates_to_one(family, kind):
    from scipy import integrate

    model = NoiseModel(family=family, noise=kind, nu=3.0 if FAMILIES[family].shape else None)
    mean, sigma = -2.0, 0.4  # proportional: sd 0.8

    def density(y):
        return float(np.exp(model.log_density(np.array([y]), np.array([[mean]]), sigma)[0, 0]))

    total, error = integrate.quad(density, -np.inf, np.inf, epsabs=1e-12, epsrel=1e-10)
    # quad's own error estimate is below 1e-9; one part in 1e-7 is far above it.
    assert error < 1e-9
    assert total == pytest.approx(1.0, abs=1e-7)


@pytest.mark.parametrize("family, kind", _FAMILY_CASES)
def test_each_family_simulation_matches_its_density(family, kind):
    # Kolmogorov-Smirnov test of 20,000 draws against the cdf that integrates the
    # density (checked above); alpha = 1e-3 per case, a fixed seed.
    from scipy import integrate

    model = NoiseModel(family=family, noise=kind, nu=3.0 if FAMILIES[family].shape else None)
    mean, sigma = -2.0, 0.4
    draws = model.rvs(np.random.default_rng(11), np.full((1, 20_000), mean), sigma)[0]
    assert stats.kstest(draws, lambda y: model.cdf(y, mean, sigma)).pvalue > 1e-3
    # The cdf is the density's integral (so the simulation is checked against the
    # density itself), and the quantile function its inverse.
    for y in (-3.1, -2.0, -1.2):
        mass, _ = integrate.quad(
            lambda t: float(np.exp(model.log_density([t], [[mean]], sigma)[0, 0])),
            -np.inf,
            y,
        )
        assert model.cdf(y, mean, sigma) == pytest.approx(mass, abs=1e-9)
        assert model.ppf(model.cdf(y, mean, sigma), mean, sigma) == pytest.approx(y, rel=1e-9)
