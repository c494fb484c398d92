"""Tests of bayes_tactile.reporting.plots: artists, labels with units, no file I/O, rendering."""

from __future__ import annotations

import math
import struct
import subprocess
import sys

import matplotlib as mpl
import numpy as np
import pytest
from matplotlib.collections import LineCollection, PolyCollection
from matplotlib.figure import Figure

from bayes_tactile.data.csv_reader import load_dataset
from bayes_tactile.data.measurements import dataset_from_arrays
from bayes_tactile.physics import paper
from bayes_tactile.physics.design import PAPER
from bayes_tactile.predict import core as predict
from bayes_tactile.reporting import plots
from bayes_tactile.reporting.plots import io as plot_io
from bayes_tactile.reporting.plots import style

NOTE = "F(90 \u00b5m) < F(60 \u00b5m): suspicious"
NAMES = ["mu0", "q", "gamma", "sigma_F", "sigma_dC"]


@pytest.fixture(scope="module")
def draws():
    """Draws around the paper's values (mu0 220 +- 17 kPa, q 0.247 +- 0.02, ...)."""
    rng = np.random.default_rng(20)
    n = 400
    mu0 = rng.normal(220e3, 17e3, n)
    C2 = rng.normal(-80e3, 30e3, n)
    return {
        "mu0": mu0,
        "C1": mu0 + C2,
        "C2": C2,
        "q": rng.normal(0.247, 0.02, n),
        "gamma": rng.normal(-0.27, 0.05, n),
        "sigma_F": np.abs(rng.normal(0.3, 0.05, n)),
        "sigma_dC": np.abs(rng.normal(0.1e-15, 0.02e-15, n)),
    }


@pytest.fixture(scope="module")
def table1():
    return load_dataset("paper-table1")


@pytest.fixture(scope="module")
def chains():
    """Two ensembles of AR(1) walkers around the paper's values, (steps, walkers, ndim)."""
    rng = np.random.default_rng(21)
    centre = np.array([220e3, 0.247, -0.27, 0.3, 0.1e-15])
    sd = np.array([17e3, 0.02, 0.05, 0.05, 0.02e-15])
    out = []
    for _ in range(2):
        x = np.empty((300, 8, 5))
        x[0] = centre + 3 * sd * rng.standard_normal((8, 5))
        for t in range(1, 300):
            x[t] = (
                centre
                + 0.9 * (x[t - 1] - centre)
                + math.sqrt(1 - 0.81) * sd * rng.standard_normal((8, 5))
            )
        out.append(x)
    return out


def force_bands(draws, seed=0):
    """The calibration curve's bands at fixed force, as the report computes them."""
    return predict.calibration_curve_bands(draws, PAPER, np.random.default_rng(seed))


def displacement_bands(draws, seed=0):
    U = predict.default_U_grid(PAPER, n=300)
    return predict.displacement_bands(draws, PAPER, U, np.random.default_rng(seed))


def residual_panels(draws, dataset, seed=0):
    rng = np.random.default_rng(seed)
    return [
        predict.residual_bands(draws, PAPER, dataset.U, getattr(dataset, o), o, rng)
        for o in dataset.observables()
    ]


def paper_curve(observable, against="U"):
    """The paper's deterministic curve: (U, F or dC), or (F, dC) with ``against="F"``."""
    U = predict.default_U_grid(PAPER, n=400)
    F, dC = predict.curves(paper.PARAMETERS, PAPER, U)
    if against == "F":
        return F[0], dC[0]
    return U, (F if observable == "F" else dC)[0]


def all_figures(draws, table1, chains):
    """One of each figure, with the realistic fake posterior."""
    rng = np.random.default_rng(22)
    prior = {
        "mu0": rng.uniform(10e3, 1000e3, 4000),
        "C2": rng.normal(-80e3, 30e3, 4000),
        "gamma": lambda g: np.where(np.abs(g) < 1, 0.5, 0.0),
    }
    N = np.array([50, 100, 200, 300])
    return {
        "dC_force": plots.dC_force_bands(
            *force_bands(draws), dataset=table1, highlight={"F": 2}, highlight_note=NOTE
        ),
        "force_displacement": plots.force_displacement_bands(
            displacement_bands(draws), dataset=table1, highlight=2
        ),
        "dC_displacement": plots.dC_displacement_bands(displacement_bands(draws), dataset=table1),
        "residual": plots.residual_plot(
            residual_panels(draws, table1), highlight={"F": 2}, highlight_note=NOTE
        ),
        "trace": plots.trace_plot(chains, NAMES, burn_in=50),
        "tau": plots.tau_plot(N, np.column_stack([N / 40.0 + j for j in range(5)]), NAMES),
        "marginals": plots.prior_posterior_marginals(draws, prior, ["mu0", "C2", "q", "gamma"]),
        "corner": plots.corner_plot(draws, ["mu0", "q", "gamma", "sigma_dC"]),
        "pareto": plots.pareto_k_plot(
            [0.1, 0.3, 0.95, 0.55],
            ["F, 30 \u00b5m", "F, 60 \u00b5m", "F, 90 \u00b5m", "dC, 30 \u00b5m"],
        ),
    }


# ----------------------------------------------------------------------------- purity


def test_importing_predict_does_not_import_matplotlib_or_h5py():
    code = (
        "import sys\n"
        "sys.modules['matplotlib'] = None\n"  # any import of it now raises ImportError
        "sys.modules['h5py'] = None\n"
        "import bayes_tactile.predict.core\n"
        "import bayes_tactile.reporting.html\n"
        "print('ok')\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "ok"


@pytest.fixture(scope="module")
def built(draws, table1, chains, tmp_path_factory):
    """Every figure, built inside an empty working directory; what was written there."""
    cwd = tmp_path_factory.mktemp("cwd")
    before = dict(mpl.rcParams)
    with pytest.MonkeyPatch.context() as patch:
        patch.chdir(cwd)
        figures = all_figures(draws, table1, chains)
    return figures, list(cwd.iterdir()), dict(mpl.rcParams) == before


def test_figure_functions_write_nothing_and_restore_rcparams(built):
    figures, written, rc_restored = built
    assert written == []
    assert rc_restored
    for fig in figures.values():
        assert isinstance(fig, Figure)
    if "matplotlib.pyplot" in sys.modules:  # corner imports pyplot; we must not register figures
        assert sys.modules["matplotlib.pyplot"].get_fignums() == []


# ----------------------------------------------------------------------------- artists


def legend_texts(fig):
    legends = [leg for ax in fig.axes for leg in [ax.get_legend()] if leg is not None] + list(
        fig.legends
    )
    return [t.get_text() for leg in legends for t in leg.get_texts()]


def test_dC_force_bands_draws_bands_data_paper_and_ring(draws, table1):
    fig = plots.dC_force_bands(
        *force_bands(draws),
        dataset=table1,
        reference=paper_curve("dC", against="F"),
        reference_label="paper's fit",
        highlight={"F": 2},
        highlight_note=NOTE,
    )
    ax = fig.axes[0]
    fills = [c for c in ax.collections if isinstance(c, PolyCollection)]
    assert len(fills) == 3  # new reading 90% (pale), mean 90%, mean 50%
    # median + 4 edges of the new-reading bands + paper + data + ring + the extrapolation line
    assert len(ax.lines) == 9
    # The force axis is labelled under the lower panel (the bands about the median).
    assert len(fig.axes) == 2 and fig.axes[1].get_shared_x_axes().joined(ax, fig.axes[1])
    assert "(N)" in fig.axes[1].get_xlabel() and "force" in fig.axes[1].get_xlabel()
    assert "C0 \u2212 C (fF)" in ax.get_ylabel() and "decrease" in ax.get_ylabel()
    labels = legend_texts(fig)
    for expected in (
        "mean curve, 90%",
        "mean curve, 50%",
        "new reading, 90%",
        "new reading, 50%",
        "data",
        NOTE,
    ):
        assert expected in labels
    assert any(label.startswith("paper's fit") for label in labels)
    data = next(line for line in ax.lines if line.get_label() == "data")
    np.testing.assert_allclose(data.get_xdata(), table1.F)
    np.testing.assert_allclose(data.get_ydata(), -table1.dC * 1e15)  # C0 - C, positive fF
    assert all(y > 0 for y in data.get_ydata())
    ring = next(line for line in ax.lines if line.get_label() == NOTE)
    np.testing.assert_allclose(ring.get_xdata(), [table1.F[2]])
    annotations = [t.get_text() for t in ax.texts]
    assert [f"{u:g} \u00b5m" for u in (30, 60, 90, 120, 150)] == [
        a for a in annotations if "\u00b5m" in a
    ]
    # The new reading's 90% band contains the mean's 90% band.
    obs = [line for line in ax.lines if line.get_linestyle() == "--"]
    lo, hi = sorted((obs[0].get_ydata(), obs[1].get_ydata()), key=np.mean)
    mean90 = fills[1].get_paths()[0].vertices[:, 1]
    assert mean90.max() <= np.nanmax(hi) + 1e-9 and mean90.min() >= np.nanmin(lo) - 1e-9


def test_dC_force_bands_without_paper_or_data(draws):
    fig = plots.dC_force_bands(*force_bands(draws, 1))
    ax = fig.axes[0]
    assert len(ax.lines) == 5  # median and four band edges only
    assert not any(label.startswith("paper") for label in legend_texts(fig))


def test_displacement_figures_label_units(draws, table1):
    fig = plots.force_displacement_bands(displacement_bands(draws, 2), dataset=table1, highlight=2)
    ax = fig.axes[0]
    assert "U (\u00b5m)" in ax.get_xlabel() and "(N)" in ax.get_ylabel()
    data = next(line for line in ax.lines if line.get_label() == "data")
    np.testing.assert_allclose(data.get_xdata(), table1.U * 1e6)
    fig = plots.dC_displacement_bands(displacement_bands(draws, 3), dataset=table1)
    assert "(fF)" in fig.axes[0].get_ylabel()
    assert len([c for c in fig.axes[0].collections if isinstance(c, PolyCollection)]) == 3


def test_residual_plot_one_panel_per_observable(draws, table1):
    fig = plots.residual_plot(
        residual_panels(draws, table1, 4), highlight={"F": 2}, highlight_note=NOTE
    )
    assert len(fig.axes) == 2
    assert "(N)" in fig.axes[0].get_ylabel() and "(fF)" in fig.axes[1].get_ylabel()
    assert "\u00b5m" in fig.axes[1].get_xlabel()
    for ax in fig.axes:
        assert (
            len([c for c in ax.collections if isinstance(c, LineCollection)]) == 2
        )  # 90% and 50% bars
    # The ring is drawn in the force panel only.
    assert any(line.get_label() == NOTE for line in fig.axes[0].lines)
    assert not any(line.get_label() == NOTE for line in fig.axes[1].lines)
    assert NOTE in legend_texts(fig)


def test_trace_plot_one_collection_per_ensemble(chains):
    fig = plots.trace_plot(chains, NAMES, burn_in=50, max_walkers=5)
    assert len(fig.axes) == len(NAMES)
    for ax in fig.axes:
        collections = [c for c in ax.collections if isinstance(c, LineCollection)]
        assert len(collections) == 2 and len(collections[0].get_segments()) == 5
        assert len(ax.lines) == 2  # one median per ensemble
    assert "kPa" in fig.axes[0].get_ylabel() and "fF" in fig.axes[-1].get_ylabel()
    assert fig.axes[-1].get_xlabel() == "step"
    with pytest.raises(ValueError, match="nsteps, nwalkers, ndim"):
        plots.trace_plot(np.zeros((10, 3)), ["a"])


def test_tau_plot_has_n_over_50_line():
    N = np.array([100.0, 200.0, 400.0])
    fig = plots.tau_plot(N, np.array([[5.0, 6.0], [7.0, 8.0], [8.0, 8.5]]), ["mu0", "q"])
    ax = fig.axes[0]
    assert len(ax.lines) == 3
    reference = [line for line in ax.lines if "N / 50" in line.get_label()]
    np.testing.assert_allclose(reference[0].get_ydata(), N / 50)
    assert ax.get_xscale() == ax.get_yscale() == "log"
    assert "steps" in ax.get_xlabel() and "steps" in ax.get_ylabel()


def test_prior_posterior_marginals(draws):
    prior = {
        "mu0": np.random.default_rng(5).uniform(10e3, 1000e3, 5000),
        "gamma": lambda g: np.full_like(g, 0.5),
    }
    fig = plots.prior_posterior_marginals(draws, prior, ["mu0", "q", "gamma", "sigma_F"], ncols=3)
    visible = [ax for ax in fig.axes if ax.get_visible()]
    assert len(visible) == 4
    assert "kPa" in visible[0].get_xlabel() and "(N)" in visible[3].get_xlabel()
    assert visible[0].patches  # the posterior histogram and the prior's stairs
    assert len(visible[2].lines) == 1  # the prior density function
    assert {"posterior", "prior"} <= set(legend_texts(fig))


def test_corner_plot_levels_and_caption(draws):
    assert plots.CORNER_LEVELS == pytest.approx((1 - math.exp(-0.5), 1 - math.exp(-2)))
    assert plots.CORNER_LEVELS == pytest.approx((0.3935, 0.8647), abs=1e-4)
    fig = plots.corner_plot(draws, ["mu0", "q", "gamma"], truths={"mu0": 219.56e3})
    assert len(fig.axes) == 9
    title = fig.get_suptitle()
    assert "39%" in title and "86%" in title
    assert "39%" in plots.CORNER_CAPTION and "86%" in plots.CORNER_CAPTION
    assert "kPa" in fig.axes[6].get_xlabel()
    with pytest.raises(ValueError, match="two parameters with spread"):
        plots.corner_plot({"a": np.ones(10), "b": np.arange(10.0)})


def test_pareto_k_plot_marks_thresholds():
    fig = plots.pareto_k_plot(np.array([0.1, 0.6, 0.9]), ["a", "b", "c"])
    ax = fig.axes[0]
    levels = sorted(
        line.get_ydata()[0]
        for line in ax.lines
        if len(set(line.get_ydata())) == 1 and len(line.get_ydata()) == 2
    )
    assert levels == pytest.approx([0.7, 1.0])  # ArviZ 0.23's good-k threshold and 1
    assert {"k \u2264 0.70: good", "0.70 < k \u2264 1: bad"} == set(legend_texts(fig))
    fig = plots.pareto_k_plot(np.array([0.1, 1.3]), ["a", "b"], threshold=0.6)
    assert {"k \u2264 0.60: good", "k > 1: very bad"} == set(legend_texts(fig))


def test_figures_draw_on_given_axes(draws):
    fig = Figure()
    ax = fig.subplots()
    out = plots.dC_force_bands(*force_bands(draws, 6), ax=ax)
    assert out is fig and len(fig.axes) == 1


# ----------------------------------------------------------------------------- rendering


def png_size(path):
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", data[16:24])


def test_render_every_figure_to_png(built, tmp_path):
    figures, _, _ = built
    for name, fig in figures.items():
        path = plots.save_figure(fig, tmp_path / name, formats=("png",), dpi=60)["png"]
        width, height = png_size(path)
        assert width > 200 and height > 150
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(f"{name}.png" for name in figures)


def test_save_figure_writes_png_and_pdf(built, tmp_path):
    written = plots.save_figure(built[0]["dC_force"], tmp_path / "calibration", dpi=60)
    assert set(written) == {"png", "pdf"}
    png_size(written["png"])
    assert written["pdf"].read_bytes()[:5] == b"%PDF-"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["calibration.pdf", "calibration.png"]


def test_save_figure_is_atomic(tmp_path, monkeypatch):
    fig = Figure()
    fig.subplots().plot([0, 1], [0, 1])
    target = plots.save_figure(fig, tmp_path / "line", formats=("png",), dpi=30)["png"]
    good = target.read_bytes()

    def broken(stream, **kwargs):
        stream.write(b"half a figure")
        raise RuntimeError("disk full")

    monkeypatch.setattr(fig, "savefig", broken)
    with pytest.raises(RuntimeError, match="disk full"):
        plots.save_figure(fig, tmp_path / "line", formats=("png",))
    assert target.read_bytes() == good
    assert sorted(p.name for p in tmp_path.iterdir()) == ["line.png"]


def test_save_figure_refusals(tmp_path):
    fig = Figure()
    with pytest.raises(FileNotFoundError, match="does not exist"):
        plot_io.save_figure(fig, tmp_path / "missing" / "x")
    with pytest.raises(ValueError, match="without its suffix"):
        plot_io.save_figure(fig, tmp_path / "x.png")


def test_style_context_is_local():
    size = mpl.rcParams["font.size"]
    with style.style_context():
        assert mpl.rcParams["font.family"] == ["DejaVu Sans"]
    assert mpl.rcParams["font.size"] == size
    assert style.tint("#0072B2", 1.0) == "#0072b2" and style.tint("#0072B2", 0.0) == "#ffffff"
    assert len(set(style.PALETTE)) == 8


# ----------------------------------------------------------------------------- data in view


def data_points(fig):
    """(x, y) of every data artist: circles of the data and the rings around them."""
    out = []
    for ax in fig.axes:
        for line in ax.lines:
            if line.get_marker() == "o" and line.get_linestyle() == "None":
                out.append((ax, np.asarray(line.get_xdata()), np.asarray(line.get_ydata())))
    return out


def assert_data_inside(fig):
    points = data_points(fig)
    assert points, "no data artists found"
    for ax, x, y in points:
        (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
        assert np.all((x0 < x) & (x < x1)), (ax.get_xlabel(), x, (x0, x1))
        assert np.all((y0 < y) & (y < y1)), (ax.get_ylabel(), y, (y0, y1))


@pytest.mark.parametrize("case", ["table1", "wrong sign", "beyond the bands"])
def test_every_data_point_lies_inside_the_axes(draws, table1, case):
    if case == "table1":
        data = table1
    elif case == "wrong sign":
        # dC declared with the opposite convention: C - C0 > 0, shown as C0 - C < 0,
        # below the bands' zero line; the figure must still show every point.
        data = dataset_from_arrays(table1.U, table1.F, -table1.dC, name="flipped")
    else:
        # Forces three times the bands' range and a negative one.
        data = dataset_from_arrays(
            table1.U, np.array([-0.5, 2.0, 30.0, 45.0, 60.0]), table1.dC * 4, name="far"
        )
    figures = [
        plots.dC_force_bands(*force_bands(draws), dataset=data, highlight={"F": 2}),
        plots.force_displacement_bands(displacement_bands(draws), dataset=data, highlight=2),
        plots.dC_displacement_bands(displacement_bands(draws), dataset=data),
        plots.residual_plot(residual_panels(draws, data), highlight={"F": 2}),
    ]
    for fig in figures:
        assert_data_inside(fig)


def test_unloading_readings_are_drawn_beside_the_loading_data_and_inside_the_axes(draws, table1):
    # Unloading: shown, not fitted; a reading of it far off the curve must
    # still be inside the axes.
    unloading = dataset_from_arrays(
        table1.U, table1.F * 0.8, table1.dC * np.array([1, 1, 1, 1, 3.0]), name="unloading"
    )
    fig = plots.dC_force_bands(*force_bands(draws), dataset=table1, unloading=unloading)
    ax = fig.axes[0]
    triangles = [line for line in ax.lines if line.get_marker() == "^"]
    assert len(triangles) == 1 and triangles[0].get_label() == "unloading (not fitted)"
    x, y = (np.asarray(v) for v in triangles[0].get_data())
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    assert np.all((x0 < x) & (x < x1)) and np.all((y0 < y) & (y < y1))
    assert_data_inside(fig)
