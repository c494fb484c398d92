"""What a reader sees in the report's figures: every point inside its axes, axes that
follow the data (not the model's whole range), and the tests and repeats told apart.

The figures are drawn from bands of a few hundred draws around the paper's values on
data of three tests with two repeats each: no sampler run, a second or two in all.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from matplotlib.lines import Line2D

from bayes_tactile.data.measurements import dataset_from_arrays
from bayes_tactile.inference.likelihood import LikelihoodConfig
from bayes_tactile.inference.noise import NoiseModel
from bayes_tactile.physics import model, paper
from bayes_tactile.physics.design import PAPER
from bayes_tactile.predict import core as predict
from bayes_tactile.reporting import plots
from bayes_tactile.reporting.plots.curves import EXTRAPOLATED_SHARE, MARGIN, data_limits

#: An axis may span at most this many times the data's range: the data, a margin of
#: MARGIN on each side, the EXTRAPOLATED_SHARE strip, and a start at zero when the
#: data begin within a third of their span of it give at most 1 + 2 (0.06) + 0.25 +
#: 1/3 = 1.7; the bands' 90% edges over that range may add a little more.
AXIS_FACTOR = 2.0
DEPTHS_UM = np.array([30.0, 60.0, 90.0, 120.0, 150.0])
TESTS, REPEATS = 3, 2


@pytest.fixture(scope="module")
def fixture():
    rng = np.random.default_rng(11)
    n = 300
    mu0 = paper.PARAMETERS["mu0"]
    draws = {
        "C1": rng.normal(500e3, 200e3, n),
        "q": rng.normal(paper.PARAMETERS["q"], 0.005, n),
        "gamma": rng.normal(paper.PARAMETERS["gamma"], 0.005, n),
        "sigma_F": np.full(n, 0.03),
        "sigma_dC": np.full(n, 0.03e-15),
    }
    draws["C2"] = draws["C1"] - rng.normal(mu0, 3e3, n)
    U = np.tile(DEPTHS_UM, TESTS * REPEATS) * 1e-6
    test = np.repeat(np.arange(1, TESTS + 1), DEPTHS_UM.size * REPEATS)
    repeat = np.tile(np.repeat(np.arange(1, REPEATS + 1), DEPTHS_UM.size), TESTS)
    F = mu0 * model.force_per_mu0(U, PAPER) + 0.03 * rng.standard_normal(U.size)
    dC = model.capacitance_change(U, paper.PARAMETERS["q"], paper.PARAMETERS["gamma"], PAPER)
    dC = dC + 0.03e-15 * rng.standard_normal(U.size)
    data = dataclasses.replace(
        dataset_from_arrays(U, F, dC, name="three-tests"), test=test, repeat=repeat
    )
    likelihood = LikelihoodConfig(
        (
            NoiseModel(observable="F", family="normal", noise="absolute"),
            NoiseModel(observable="dC", family="normal", noise="absolute"),
        )
    )
    return draws, data, likelihood


def _figures(fixture):
    draws, data, likelihood = fixture
    rng = np.random.default_rng(3)
    U_max = 1.4 * data.U.max()
    mean, observed = predict.calibration_curve_bands(
        draws, PAPER, rng, likelihood, U_max=2 * data.U.max(), F_max=1.4 * data.F.max()
    )
    bands = predict.displacement_bands(
        draws, PAPER, predict.default_U_grid(PAPER, U_max, n=60), rng, likelihood
    )
    F = data.F
    spread = 0.2 + 0.05 * F
    yield "dC_force", plots.dC_force_bands(mean, observed, dataset=data), (F, data.dC)
    yield "F_U", plots.force_displacement_bands(bands, dataset=data), (data.U, F)
    yield "dC_U", plots.dC_displacement_bands(bands, dataset=data), (data.U, data.dC)
    read_back = plots.read_back_plot(
        F, F + 0.01, F - spread, F + spread, test=data.test, repeat=data.repeat
    )
    yield "read_back", read_back, (F, None)


def _marker_lines(ax):
    """The axes' data markers (lines drawn without a line)."""
    return [
        line
        for line in ax.get_lines()
        if isinstance(line, Line2D) and line.get_linestyle() in ("None", "none", "")
    ]


def test_every_data_point_lies_inside_every_axis(fixture):
    for name, fig, _ in _figures(fixture):
        for ax in fig.axes:
            (x0, x1), (y0, y1) = sorted(ax.get_xlim()), sorted(ax.get_ylim())
            lines = _marker_lines(ax)
            assert lines, (name, "no data markers")
            for line in lines:
                x, y = (np.asarray(v, dtype=float) for v in line.get_data())
                assert np.all((x0 <= x) & (x <= x1)), (name, line.get_label())
                assert np.all((y0 <= y) & (y <= y1)), (name, line.get_label())


def test_the_axes_follow_the_data_not_the_model_range(fixture):
    from bayes_tactile.physics import units

    for name, fig, (x, y) in _figures(fixture):
        ax = fig.axes[0]
        x_shown = x * units.TO_UM if name.endswith("_U") else x
        span = np.ptp(x_shown)
        low, high = ax.get_xlim()
        assert high - low <= AXIS_FACTOR * span, (name, low, high, span)
        assert high >= x_shown.max() and low <= x_shown.min(), name
        if y is not None and name != "read_back":
            y_shown = units.shown("dC", y) if name.startswith("dC") else y
            low, high = ax.get_ylim()
            assert high - low <= AXIS_FACTOR * np.ptp(y_shown), (name, low, high)
        # Half the sensor's thickness (the model's range) is far beyond these data.
        if name.endswith("_U"):
            assert high < 0.5 * PAPER.H * units.TO_UM


def test_tests_and_repeats_are_labelled_in_every_figure(fixture):
    expected = {f"test {t}, repeat {r}" for t in (1, 2, 3) for r in (1, 2)}
    for name, fig, _ in _figures(fixture):
        texts = {t.get_text() for legend in fig.legends for t in legend.get_texts()}
        for ax in fig.axes:
            if ax.get_legend() is not None:
                texts |= {t.get_text() for t in ax.get_legend().get_texts()}
        assert expected <= texts, (name, sorted(texts))
        # One marker style per repeat and one colour per test.
        groups = [
            line for ax in fig.axes for line in _marker_lines(ax) if "test" in line.get_label()
        ]
        assert len({line.get_marker() for line in groups}) == REPEATS, name
        assert len({line.get_markeredgecolor() for line in groups}) == TESTS, name


def test_data_without_labels_are_one_group_called_data(fixture):
    draws, data, likelihood = fixture
    plain = dataclasses.replace(data, test=None, repeat=None)
    mean, observed = predict.calibration_curve_bands(
        draws, PAPER, np.random.default_rng(1), likelihood, F_max=1.4 * data.F.max()
    )
    fig = plots.dC_force_bands(mean, observed, dataset=plain)
    labels = {line.get_label() for line in _marker_lines(fig.axes[0])}
    assert "data" in labels and not any("test" in label for label in labels)


def test_data_limits_margin_extrapolation_and_zero():
    # Data from 30 to 150: they start within a third of their span of zero, so the axis
    # starts at zero; above, the margin and the extrapolated share of the span.
    low, high = data_limits(np.array([30.0, 150.0]), beyond=EXTRAPOLATED_SHARE)
    assert low == 0.0 and high == pytest.approx(150 + (EXTRAPOLATED_SHARE + MARGIN) * 120)
    # Data far from zero: the axis starts just below them.
    low, high = data_limits(np.array([100.0, 110.0]))
    assert low == pytest.approx(100 - MARGIN * 10) and high == pytest.approx(110 + MARGIN * 10)
