"""Tests of bayes_tactile.predict.core: bands, fixed-force interpolation, curves, inversion."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import optimize, stats

from bayes_tactile.physics import model
from bayes_tactile.physics.design import PAPER
from bayes_tactile.predict import core as predict
from bayes_tactile.predict.bands import new_observations

TRUTH = {"mu0": 219.56e3, "q": 0.2469, "gamma": -0.2720}


def fake_posterior(rng, n=400):
    """Draws around the paper's values, as a sampler would give them."""
    return {
        "mu0": rng.normal(220e3, 17e3, n),
        "q": rng.normal(0.247, 0.02, n),
        "gamma": rng.normal(-0.27, 0.05, n),
        "sigma_F": np.abs(rng.normal(0.3, 0.05, n)),
        "sigma_dC": np.abs(rng.normal(0.1e-15, 0.02e-15, n)),
    }


def tight_posterior(n=40, **noise):
    """Every draw at the truth: the inversion's statistics alone are tested."""
    draws = {name: np.full(n, value) for name, value in TRUTH.items()}
    draws.update({name: np.full(n, value) for name, value in noise.items()})
    return draws


def true_displacement(F):
    """U with contact_force(U) = F, by an independent root finder (brentq)."""
    return optimize.brentq(
        lambda U: float(model.contact_force(U, TRUTH["mu0"], PAPER)) - F, 1e-9, 0.8e-3, xtol=1e-15
    )


def true_dC(U):
    return float(model.capacitance_change(U, TRUTH["q"], TRUTH["gamma"], PAPER))


# ----------------------------------------------------------------------------- bands


def test_bands_equal_numpy_quantile():
    values = np.random.default_rng(0).normal(size=(1001, 7))
    probs = (0.05, 0.25, 0.5, 0.75, 0.95)
    np.testing.assert_array_equal(predict.bands(values, probs), np.quantile(values, probs, axis=0))
    assert predict.bands(values).shape == (5, 7)


def test_bands_on_known_draws():
    # 0, 1, ..., 100: the p-quantile (linear interpolation) is 100 p exactly.
    values = np.arange(101.0)[:, None] * np.ones((1, 3))
    np.testing.assert_allclose(
        predict.bands(values), np.array([5, 25, 50, 75, 95.0])[:, None] * [1, 1, 1]
    )


def test_bands_refuse_nan_and_bad_probs():
    values = np.ones((4, 2))
    values[1, 1] = np.nan
    with pytest.raises(ValueError, match="nan_bands"):
        predict.bands(values)
    with pytest.raises(ValueError, match="probs"):
        predict.bands(np.ones((4, 2)), probs=(0.5, 1.5))


def test_nan_bands_count_and_match_nanquantile():
    rng = np.random.default_rng(1)
    values = rng.normal(size=(50, 4))
    values[:10, 1] = np.nan
    values[:, 3] = np.nan
    quantiles, count = predict.nan_bands(values, (0.1, 0.5, 0.9))
    np.testing.assert_array_equal(count, [50, 40, 50, 0])
    np.testing.assert_allclose(quantiles[:, 1], np.quantile(values[10:, 1], (0.1, 0.5, 0.9)))
    np.testing.assert_allclose(quantiles[:, 0], np.quantile(values[:, 0], (0.1, 0.5, 0.9)))
    assert np.all(np.isnan(quantiles[:, 3]))


def nanquantile_by_column(values, probs):
    """numpy.nanquantile column by column; NaN for a column without finite values."""
    out = np.full((len(probs), values.shape[1]), np.nan)
    for j in range(values.shape[1]):
        if np.isfinite(values[:, j]).any():
            out[:, j] = np.nanquantile(values[:, j], probs)
    return out


def assert_quantiles_match(values, probs):
    quantiles, count = predict.nan_bands(values, probs)
    expected = nanquantile_by_column(values, probs)
    np.testing.assert_array_equal(count, np.sum(~np.isnan(values), axis=0))
    np.testing.assert_array_equal(np.isnan(quantiles), np.isnan(expected))
    scale = np.nanmax(np.abs(values), axis=0, initial=0.0)
    np.testing.assert_allclose(quantiles, expected, rtol=1e-12, atol=1e-300)
    # To within rounding of the largest value in the column (a lerp across a sign
    # change may cancel); in practice the values are numpy's bit for bit.
    assert np.all(np.abs(quantiles - expected)[:, count > 0] <= 1e-15 * scale[count > 0])


def test_nan_bands_equal_nanquantile_on_random_columns_with_nan():
    rng = np.random.default_rng(7)
    probs = (0.0, 0.01, 0.05, 0.25, 0.5, 0.75, 0.95, 0.99, 1.0, 1 / 3)
    for ndraws in (1, 2, 3, 10, 101, 1000):
        values = rng.normal(size=(ndraws, 40)) * rng.lognormal(0, 3, size=40)
        values[rng.random(values.shape) < rng.uniform(0, 0.6, size=40)] = np.nan
        values[:, 0] = np.nan  # no finite value
        values[:, 1] = np.nan
        values[rng.integers(ndraws), 1] = 2.5  # one finite value
        values[:, 2] = 3.0  # ties only
        values[: ndraws // 2, 3] = np.nan  # NaN at the start
        values[ndraws // 2 :, 4] = np.nan  # and at the end
        values[:, 5] = np.round(values[:, 5])  # ties among others
        assert_quantiles_match(values, probs)
        quantiles, count = predict.nan_bands(values, probs)
        assert np.all(np.isnan(quantiles[:, 0])) and count[0] == 0
        np.testing.assert_array_equal(quantiles[:, 1], 2.5)
        np.testing.assert_array_equal(quantiles[:, 2], 3.0)


def test_nan_bands_of_all_nan_or_empty_columns():
    for shape in ((5, 3), (0, 3), (5, 0)):
        quantiles, count = predict.nan_bands(np.full(shape, np.nan), (0.5, 0.9))
        assert quantiles.shape == (2, shape[1]) and np.all(np.isnan(quantiles))
        np.testing.assert_array_equal(count, np.zeros(shape[1]))


def test_nan_bands_leave_their_input_unchanged():
    values = np.random.default_rng(8).normal(size=(30, 4))
    values[::3, 1] = np.nan
    copy = values.copy()
    predict.nan_bands(values)
    np.testing.assert_array_equal(values, copy)


@settings(max_examples=150)
@given(
    data=st.data(),
    ndraws=st.integers(1, 40),
    ncols=st.integers(1, 5),
    probs=st.lists(st.floats(0.0, 1.0), min_size=1, max_size=6),
)
def test_nan_bands_equal_nanquantile_property(data, ndraws, ncols, probs):
    element = st.one_of(
        st.floats(-1e6, 1e6, allow_subnormal=False), st.just(np.nan), st.sampled_from([0.0, 1.0])
    )
    flat = data.draw(st.lists(element, min_size=ndraws * ncols, max_size=ndraws * ncols))
    assert_quantiles_match(np.array(flat, dtype=float).reshape(ndraws, ncols), probs)


# ----------------------------------------------------------------------------- fixed force


def two_straight_lines():
    """Draw 0: F = U, y = 2U; draw 1: F = 2U, y = U; U in [0, 1]."""
    U = np.linspace(0.0, 1.0, 11)
    return np.vstack([U, 2 * U]), np.vstack([2 * U, U])


def test_interpolate_to_force_by_hand():
    F, y = two_straight_lines()
    out = predict.interpolate_to_force(F, y, [0.5, 1.0, 1.5, 2.5])
    # At F = 0.5: draw 0 has U = 0.5, y = 1; draw 1 has U = 0.25, y = 0.25.
    # At F = 1.5 only draw 1 reaches (U = 0.75, y = 0.75); F = 2.5 nobody.
    expected = np.array([[1.0, 2.0, np.nan, np.nan], [0.25, 0.5, 0.75, np.nan]])
    np.testing.assert_allclose(out, expected, rtol=0, atol=1e-15)


def test_bands_at_fixed_force_by_hand():
    F, y = two_straight_lines()
    result = predict.bands_at_fixed_force(
        F, y, [0.5, 1.5, 2.5], probs=(0.05, 0.5), min_coverage=0.0
    )
    np.testing.assert_array_equal(result.n_covering, [2, 1, 0])
    # Two values 0.25 and 1: the p-quantile is 0.25 + p * 0.75.
    np.testing.assert_allclose(result.quantiles[:, 0], [0.25 + 0.05 * 0.75, 0.625])
    np.testing.assert_allclose(result.quantiles[:, 1], [0.75, 0.75])
    assert np.all(np.isnan(result.quantiles[:, 2]))
    np.testing.assert_allclose(result.quantile(0.5), [0.625, 0.75, np.nan])
    # With the default min_coverage only fully covered forces keep a band.
    default = predict.bands_at_fixed_force(F, y, [0.5, 1.5], probs=(0.5,))
    assert np.isfinite(default.quantiles[0, 0]) and np.isnan(default.quantiles[0, 1])


def test_interpolate_to_force_equals_loop_of_np_interp():
    rng = np.random.default_rng(2)
    F = np.cumsum(rng.uniform(0.01, 1.0, size=(30, 25)), axis=1)
    y = rng.normal(size=F.shape)
    grid = np.linspace(-1.0, 20.0, 97)
    grid[5] = F[3, 7]  # a query exactly on a node
    out = predict.interpolate_to_force(F, y, grid)
    for i in range(F.shape[0]):
        expected = np.interp(grid, F[i], y[i], left=np.nan, right=np.nan)
        np.testing.assert_allclose(out[i], expected, rtol=1e-12, atol=1e-12)


def test_interpolate_to_force_refuses_decreasing_force():
    F, y = two_straight_lines()
    F[1, 4] = F[1, 3]
    with pytest.raises(ValueError, match="draw 1 is not strictly increasing"):
        predict.interpolate_to_force(F, y, [0.5])


# ----------------------------------------------------------------------------- curves


def test_curves_equal_loop_over_model():
    draws = fake_posterior(np.random.default_rng(3), n=25)
    U = predict.default_U_grid(PAPER, n=60)
    F, dC = predict.curves(draws, PAPER, U)
    assert F.shape == dC.shape == (25, 60)
    for i in range(25):
        np.testing.assert_allclose(F[i], model.contact_force(U, draws["mu0"][i], PAPER), rtol=1e-13)
        np.testing.assert_allclose(
            dC[i],
            model.capacitance_change(U, draws["q"][i], draws["gamma"][i], PAPER),
            rtol=1e-13,
        )
    assert np.all(dC < 0) and np.all(np.diff(F, axis=1) > 0)


def test_curves_accept_equivalent_parametrisations():
    U = np.array([30e-6, 150e-6])
    F, dC = predict.curves(TRUTH, PAPER, U)
    C10, C01 = 70.25e3, 39.53e3
    other = {"C10": [C10], "C01": [C01], "q_eps_r": [TRUTH["q"] * PAPER.eps_r], "gamma": [-0.272]}
    F2, dC2 = predict.curves(other, PAPER, U)
    np.testing.assert_allclose(F2, F, rtol=1e-12)
    np.testing.assert_allclose(dC2, dC, rtol=1e-12)
    C1C2 = {"C1": [2 * C10], "C2": [-2 * C01], "q": [0.2469], "gamma": [-0.272]}
    np.testing.assert_allclose(predict.curves(C1C2, PAPER, U)[0], F, rtol=1e-12)


def test_curves_refuse_bad_input():
    with pytest.raises(ValueError, match="outside the model's domain"):
        predict.curves(TRUTH, PAPER, [0.9e-3])
    with pytest.raises(KeyError, match="gamma"):
        predict.curves({"mu0": [1.0], "q": [0.2]}, PAPER, [1e-4])
    with pytest.raises(ValueError, match="differ in length"):
        predict.curves({"mu0": [1.0, 2.0], "q": [0.2], "gamma": [0.1]}, PAPER, [1e-4])
    with pytest.raises(ValueError, match="disagree"):
        predict.curves({"mu0": [1.0], "q": [0.2], "q_eps_r": [0.2], "gamma": [0.1]}, PAPER, [1e-4])


# ----------------------------------------------------------------------------- noise


def test_observation_noise_normal_absolute_and_proportional():
    rng = np.random.default_rng(4)
    n = 20000
    mean = np.vstack([np.full(n, 2.0), np.full(n, -3.0)])
    sigma = np.array([0.5, 0.1])
    new = predict.observation_noise(rng, mean, "normal", "absolute", sigma)
    z = (new - mean) / sigma[:, None]
    # Sample mean and sd of n standard normals: sd 1/sqrt(n) and 1/sqrt(2n); 4 sd.
    assert np.all(np.abs(z.mean(axis=1)) < 4 / math.sqrt(n))
    assert np.all(np.abs(z.std(axis=1) - 1) < 4 / math.sqrt(2 * n))
    new = predict.observation_noise(rng, mean, "normal", "proportional", sigma)
    z = (new - mean) / (sigma[:, None] * np.abs(mean))
    assert np.all(np.abs(z.std(axis=1) - 1) < 4 / math.sqrt(2 * n))


def test_observation_noise_student_t_has_scale_sigma():
    rng = np.random.default_rng(5)
    mean = np.zeros((2, 5000))
    sigma, nu = np.array([2.0, 0.5]), np.array([3.0, 10.0])
    new = predict.observation_noise(rng, mean, "student_t", "absolute", sigma, nu)
    for i in range(2):
        assert stats.kstest(new[i], stats.t(df=nu[i], scale=sigma[i]).cdf).pvalue > 1e-3


def test_observation_noise_refusals():
    rng = np.random.default_rng(6)
    with pytest.raises(TypeError, match="Generator"):
        predict.observation_noise(
            np.random.RandomState(0), np.zeros((2, 2)), "normal", "absolute", 1.0
        )
    with pytest.raises(ValueError, match="family"):
        predict.observation_noise(rng, np.zeros((2, 2)), "cauchy", "absolute", 1.0)
    with pytest.raises(ValueError, match="noise kind"):
        predict.observation_noise(rng, np.zeros((2, 2)), "normal", "relative", 1.0)
    with pytest.raises(ValueError, match="needs nu"):
        predict.observation_noise(rng, np.zeros((2, 2)), "student_t", "absolute", 1.0)
    with pytest.raises(ValueError, match="shape"):
        predict.observation_noise(rng, np.zeros((2, 2)), "normal", "absolute", [1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="positive"):
        predict.observation_noise(rng, np.zeros((2, 2)), "normal", "absolute", [1.0, -1.0])


def test_noise_model_inferred_from_names_or_given():
    draws = {"sigma_dC_rel": [0.1], "nu_dC": [5.0]}
    noise, sigma, nu = predict.noise_parameters(draws, "dC")
    assert (noise.family, noise.noise) == ("student_t", "proportional")
    noise, sigma, nu = predict.noise_parameters(
        {"mu0": [1.0, 2.0]}, "F", {"F": predict.NoiseModel(sigma=0.2)}
    )
    np.testing.assert_array_equal(sigma, [0.2, 0.2])
    assert nu is None
    with pytest.raises(KeyError, match="sigma_F"):
        predict.noise_parameters({"mu0": [1.0]}, "F")


# ----------------------------------------------------------------------------- inversion


def test_force_from_dC_matches_linearised_posterior():
    # One draw, Gaussian noise: away from the prior's edges the posterior in F is
    # close to N(F*, (sigma / slope)^2) with slope = d dC / dF at F*.
    sigma = 0.1e-15
    draws = tight_posterior(n=1, sigma_dC=sigma)
    F_true = 2.0
    U = true_displacement(F_true)
    h = 1e-9
    slope = (true_dC(U + h) - true_dC(U - h)) / (
        float(model.contact_force(U + h, TRUTH["mu0"], PAPER))
        - float(model.contact_force(U - h, TRUTH["mu0"], PAPER))
    )
    result = predict.predict_force_from_dC(
        draws, PAPER, true_dC(U), np.random.default_rng(7), samples_per_draw=20000
    )
    sd = sigma / abs(slope)
    assert abs(result.median - F_true) < 0.03 * sd
    half_width = 0.5 * (result.upper - result.lower)
    # 20000 samples: the 5% and 95% quantiles are known to about 1.5% of an sd.
    assert half_width == pytest.approx(1.6449 * sd, rel=0.03)
    assert result.samples.size == 20000 and result.quantity == "F" and result.unit == "N"
    assert result.n_draws_reaching == 1


@pytest.mark.parametrize(
    "noise, family_noise",
    [
        ({"sigma_dC": 0.1e-15}, "normal/absolute"),
        ({"sigma_dC_rel": 0.03, "nu_dC": 4.0}, "student_t/proportional"),
    ],
)
def test_force_from_dC_interval_covers_truth_at_its_level(noise, family_noise):
    # 200 replicates: true forces uniform on [0.5, 6] N (inside the prior's range,
    # 0.195-16.6 N, and far from its edges, so that no heavy-tailed reading falls
    # beyond the attainable -9.07 fF and is refused), a reading simulated with the
    # draws' own noise, and a posterior concentrated at the truth. The 90% interval must
    # cover the true force 180 +- 3 binomial sd times: sd = sqrt(200 * 0.9 * 0.1) = 4.24.
    rng = np.random.default_rng(8)
    draws = tight_posterior(**noise)
    nm, sigma, nu = predict.noise_parameters(draws, "dC")
    assert f"{nm.family}/{nm.noise}" == family_noise
    n_rep, covered = 200, 0
    for F_true in rng.uniform(0.5, 6.0, n_rep):
        mean = np.array([[true_dC(true_displacement(F_true))]])
        reading = predict.observation_noise(
            rng, mean, nm.family, nm.noise, sigma[:1], None if nu is None else nu[:1]
        )
        result = predict.predict_force_from_dC(
            draws, PAPER, float(reading[0, 0]), rng, samples_per_draw=25
        )
        covered += result.lower <= F_true <= result.upper
    assert abs(covered - 0.9 * n_rep) <= 3 * math.sqrt(n_rep * 0.9 * 0.1)


def test_dC_from_force_interval_covers_new_readings():
    # The predictive of a new reading at a known force: with the truth as posterior,
    # new readings fall in the 90% interval 90% of the time (2000 readings, 3 sd).
    rng = np.random.default_rng(9)
    sigma = 0.1e-15
    draws = tight_posterior(n=200, sigma_dC=sigma)
    F_true = 3.0
    result = predict.predict_dC_from_force(draws, PAPER, F_true, rng, samples_per_draw=20)
    dC_true = true_dC(true_displacement(F_true))
    # The median of 4000 normal samples has sd 1.2533 sigma / sqrt(4000); 4 sd.
    assert result.median == pytest.approx(dC_true, abs=4 * 1.2533 * sigma / math.sqrt(4000))
    np.testing.assert_allclose(result.U, true_displacement(F_true), rtol=1e-9)
    readings = dC_true + sigma * rng.standard_normal(2000)
    inside = np.mean((result.lower <= readings) & (readings <= result.upper))
    assert abs(inside - 0.9) <= 3 * math.sqrt(0.9 * 0.1 / 2000) + 0.01  # + interval's own MC error
    assert result.quantity == "dC" and result.unit == "F" and result.n_draws_reaching == 200


def test_inverse_predictions_refuse_out_of_range_inputs():
    rng = np.random.default_rng(10)
    draws = tight_posterior(sigma_dC=0.1e-15)
    with pytest.raises(ValueError, match=r"positive.*C - C0.*-3e-15"):
        predict.predict_force_from_dC(draws, PAPER, 3e-15, rng)
    # The paper's curve reaches about -9.07 fF at U = 500 um.
    with pytest.raises(ValueError, match=r"-1e-14 F .*outside the range.*-9\.07 fF"):
        predict.predict_force_from_dC(draws, PAPER, -10e-15, rng)
    # Allowed once U_max is raised to where the curve reaches -9.8 fF.
    predict.predict_force_from_dC(draws, PAPER, -9.5e-15, rng, U_max=0.7e-3)
    with pytest.raises(ValueError, match="U_max"):
        predict.predict_force_from_dC(draws, PAPER, -3e-15, rng, U_max=0.9e-3)
    # Forces: the model's range is [F(0+), F(500 um)] = [0.195, 16.6] N.
    with pytest.raises(ValueError, match=r"0\.1 N .*\[0\.195\d*, 16\.6\d*\] N"):
        predict.predict_dC_from_force(draws, PAPER, 0.1, rng)
    with pytest.raises(ValueError, match=r"30\.0 N .*outside"):
        predict.predict_dC_from_force(draws, PAPER, 30.0, rng)
    with pytest.raises(ValueError, match="level"):
        predict.predict_dC_from_force(draws, PAPER, 2.0, rng, level=90)


def test_dC_from_force_leaves_out_draws_that_cannot_reach():
    draws = tight_posterior(n=2, sigma_dC=0.1e-15)
    draws["mu0"] = np.array([219.56e3, 50e3])  # the soft draw reaches only 3.8 N at 500 um
    result = predict.predict_dC_from_force(draws, PAPER, 10.0, np.random.default_rng(11))
    assert result.n_draws_reaching == 1 and set(result.draw_index) == {0}


# ----------------------------------------------------------------------------- band bundles


def test_observation_bands_of_a_point_posterior_are_mean_plus_normal_quantiles():
    # All draws at the truth: the mean band collapses onto the curve and a new
    # reading's 5% and 95% quantiles are mean -+ 1.6449 sigma. With 2000 readings
    # per point the 5% quantile has sd sqrt(0.05 * 0.95 / 2000) / 0.1031 = 0.047 sigma;
    # allow 5 sd.
    sigma_F, sigma_dC = 0.3, 0.1e-15
    draws = tight_posterior(n=500, sigma_F=sigma_F, sigma_dC=sigma_dC)
    U = predict.default_U_grid(PAPER, n=40)
    result = predict.displacement_bands(draws, PAPER, U, np.random.default_rng(12), new_per_draw=4)
    F_true = model.contact_force(U, TRUTH["mu0"], PAPER)
    np.testing.assert_allclose(result.get("F_mean", 0.05), F_true, rtol=1e-12)
    np.testing.assert_allclose(
        result.get("F_obs", 0.05), F_true - 1.6449 * sigma_F, atol=5 * 0.047 * sigma_F
    )
    np.testing.assert_allclose(
        result.get("F_obs", 0.95), F_true + 1.6449 * sigma_F, atol=5 * 0.047 * sigma_F
    )
    F_grid = np.linspace(0.5, 10.0, 30)
    mean, observed = predict.dC_bands_at_fixed_force(
        draws, PAPER, F_grid, np.random.default_rng(13)
    )
    dC_true = [true_dC(true_displacement(F)) for F in F_grid]
    # Linear interpolation on the 400-point (1.25 um) U grid: the error h^2 |y''| / 8
    # is largest where the curve bends most, about 2e-4 relative at 0.5 N.
    np.testing.assert_allclose(mean.quantile(0.5), dC_true, rtol=5e-4)
    np.testing.assert_allclose(
        observed.quantile(0.95), np.array(dC_true) + 1.6449 * sigma_dC, atol=5 * 0.047 * sigma_dC
    )
    np.testing.assert_array_equal(observed.n_covering, 500)


def test_noise_model_from_likelihood_objects():
    # A configuration with get(observable) (the likelihood's LikelihoodConfig), whose
    # entries are noise models; the model is attached to the observable asked for.
    from bayes_tactile.inference.likelihood import LikelihoodConfig

    config = LikelihoodConfig((predict.NoiseModel("F", family="student_t", nu=4.0),))
    draws = {"sigma_F": [0.2, 0.3]}
    noise, sigma, nu = predict.noise_parameters(draws, "F", config)
    assert (noise.family, noise.noise, noise.observable) == ("student_t", "absolute", "F")
    np.testing.assert_array_equal(nu, [4.0, 4.0])
    np.testing.assert_array_equal(sigma, [0.2, 0.3])
    with pytest.raises(ValueError, match="no noise model for dC"):
        predict.noise_parameters(draws, "dC", config)
    with pytest.raises(TypeError, match="likelihood must be a NoiseModel"):
        predict.noise_parameters(draws, "F", object())


def test_count_nodes_le_equals_a_brute_force_count():
    from bayes_tactile.predict.bands import count_nodes_le as _count_nodes_le

    rng = np.random.default_rng(3)
    nodes = np.sort(rng.normal(size=(50, 40)), axis=1)
    x = rng.normal(size=(50, 30))
    x[0, :5] = nodes[0, :5]  # ties count the node
    x[1, 0] = np.nan  # NaN counts every node
    expected = np.array(
        [
            [np.sum(nodes[r] <= v) if np.isfinite(v) else nodes.shape[1] for v in x[r]]
            for r in range(50)
        ]
    )
    np.testing.assert_array_equal(_count_nodes_le(nodes, x), expected)


# ----------------------------------------------------------------------------- same results


def reference_observations(rng, mean, noise, sigma, nu, per_draw):
    """The new observations as before: the means and noise parameters repeated."""
    return predict.observation_noise(
        rng,
        np.repeat(mean, per_draw, axis=0),
        noise.family,
        noise.noise,
        np.repeat(sigma, per_draw),
        None if nu is None else np.repeat(nu, per_draw),
    )


@pytest.mark.parametrize("family", ["normal", "student_t"])
@pytest.mark.parametrize("kind", ["absolute", "proportional"])
@pytest.mark.parametrize("per_draw", [1, 3])
def test_new_observations_equal_those_of_repeated_arrays(family, kind, per_draw):
    rng = np.random.default_rng(9)
    mean = rng.normal(size=(20, 7))
    mean[3, 2:] = np.nan
    sigma = rng.uniform(0.1, 1.0, 20)
    nu = rng.uniform(2.5, 9.0, 20) if family == "student_t" else None
    noise = predict.NoiseModel(family=family, noise=kind)
    new = new_observations(np.random.default_rng(10), mean, noise, sigma, nu, per_draw)
    expected = reference_observations(np.random.default_rng(10), mean, noise, sigma, nu, per_draw)
    assert new.shape == (20 * per_draw, 7)
    np.testing.assert_array_equal(new, expected)  # bit for bit, NaN where the mean is NaN


def test_dC_bands_at_fixed_force_equal_the_composition_of_the_public_functions():
    # The bands as they were computed before: interpolation inside
    # bands_at_fixed_force, a second one for the readings, repeated arrays and
    # numpy.nanquantile. Same draws and seed: the same numbers.
    draws = fake_posterior(np.random.default_rng(11), n=300)
    draws["sigma_dC"] = draws["sigma_dC"] * 20
    U = predict.default_U_grid(PAPER, n=120)
    F_grid = np.linspace(0.1, 12.0, 60)  # below F(0+) and beyond some draws' range
    probs = (0.05, 0.5, 0.95)
    for coverage in (0.0, 0.99):
        mean, observed = predict.dC_bands_at_fixed_force(
            draws, PAPER, F_grid, np.random.default_rng(12), U_grid=U, probs=probs,
            min_coverage=coverage, new_per_draw=3,
        )  # fmt: skip
        F, dC = predict.curves(draws, PAPER, U)
        at_force = predict.interpolate_to_force(F, dC, F_grid)
        noise, sigma, nu = predict.noise_parameters(draws, "dC")
        new = reference_observations(np.random.default_rng(12), at_force, noise, sigma, nu, 3)
        count = np.sum(~np.isnan(at_force), axis=0)
        keep = (count > 0) & (count >= coverage * at_force.shape[0])
        expected_mean = nanquantile_by_column(at_force, probs)
        expected_mean[:, ~keep] = np.nan
        expected_obs = nanquantile_by_column(new, probs)
        expected_obs[:, ~keep] = np.nan
        np.testing.assert_allclose(mean.quantiles, expected_mean, rtol=1e-12, atol=0)
        np.testing.assert_allclose(observed.quantiles, expected_obs, rtol=1e-12, atol=0)
        np.testing.assert_array_equal(mean.n_covering, count)
        np.testing.assert_array_equal(observed.n_covering, count)
        assert np.isnan(mean.quantiles[:, 0]).all() and np.isfinite(mean.quantiles[:, 5]).all()
