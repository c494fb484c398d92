"""Figures of the sensor's response: posterior bands against force and displacement.

Each function draws bands already computed by :mod:`bayes_tactile.predict.core`
(SI units) and returns the Figure. Capacitance is shown as the decrease
``C0 - C`` in femtofarads (eq. 12 gives ``C - C0 < 0``, docs/paper.md §4). Bands
are central 50% and 90% intervals: of the mean curve in blue (opaque tints, so
overlaps keep their legend's colours), of a new reading in orange lines.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from bayes_tactile.data.measurements import Dataset
from bayes_tactile.physics import units
from bayes_tactile.predict import core as predict
from bayes_tactile.reporting.plots.style import (
    MICRO,
    ROLE_COLORS,
    contain_points,
    data_groups,
    figure_legend,
    figure_of,
    new_figure,
    styled,
    tint,
)

Reference = tuple[np.ndarray, np.ndarray] | None
Highlight = int | Sequence[int] | Mapping[str, int | Sequence[int]] | None

FORCE_LABEL = "applied force F (N)"
DISPLACEMENT_LABEL = f"punch displacement U ({MICRO}m)"
CAPACITANCE_LABEL = "capacitance decrease C0 \u2212 C (fF)"
#: Shown beyond the largest measured value, as a share of the data's span.
EXTRAPOLATED_SHARE = 0.25
#: Margin around the data, as a share of the axis span.
MARGIN = 0.06
#: A data point (its marker and colour per group) and the ring around a suspicious one.
_POINT: dict[str, Any] = {"ls": "none", "ms": 6, "mfc": "white", "mew": 1.5, "zorder": 5}
_RING: dict[str, Any] = {"ls": "none", "marker": "o", "ms": 13, "mfc": "none", "mew": 2.0}
_RING.update(mec=ROLE_COLORS["highlight"], zorder=6)


def _figure_and_axes(ax: Axes | None, figsize: tuple[float, float]) -> tuple[Figure, Axes]:
    if ax is None:
        return new_figure(figsize)
    return figure_of(ax), ax


def _indices(highlight: Highlight, n: int, observable: str | None = None) -> list[int]:
    """Return the indices to ring; a mapping gives them per observable (``{"F": 2}``)."""
    if isinstance(highlight, Mapping):
        highlight = highlight.get(observable) if observable is not None else None
    if highlight is None:
        return []
    chosen = [int(i) for i in np.atleast_1d(highlight)]
    for i in chosen:
        if not -n <= i < n:
            raise IndexError(f"highlight index {i} is out of range for {n} data points")
    return sorted({i % n for i in chosen})


def _at(quantiles: np.ndarray, probs: np.ndarray, p: float) -> np.ndarray:
    return quantiles[predict.prob_index(probs, p)]


def _draw_bands(
    ax: Axes,
    x: np.ndarray,
    mean: np.ndarray,
    observed: np.ndarray,
    probs: np.ndarray,
    legend: bool = True,
) -> None:
    """The mean curve's bands as fills, a new reading's as lines drawn last (never hidden)."""
    obs, mu = ROLE_COLORS["observation"], ROLE_COLORS["mean"]
    fills = (
        (observed, 0.05, tint(obs, 0.3), None),
        (mean, 0.05, tint(mu, 0.35), "mean curve, 90%"),
        (mean, 0.25, tint(mu, 0.65), "mean curve, 50%"),
    )
    for bands, p, color, text in fills:
        label = text if legend else None
        ax.fill_between(
            x, _at(bands, probs, p), _at(bands, probs, 1.0 - p), color=color, lw=0, label=label
        )
    ax.plot(
        x, _at(mean, probs, 0.5), color=mu, lw=1.6, label="posterior median" if legend else None
    )
    for p, style, text in ((0.05, "--", "new reading, 90%"), (0.25, ":", "new reading, 50%")):
        for q, name in ((p, text), (1.0 - p, None)):
            label = name if legend else None
            ax.plot(x, _at(observed, probs, q), color=obs, lw=1.3, ls=style, label=label)


def _draw_data(
    ax: Axes,
    x: np.ndarray,
    y: np.ndarray,
    dataset: Dataset | None,
    highlight: list[int],
    highlight_note: str | None,
    legend: bool = True,
    *,
    test: np.ndarray | None = None,
    repeat: np.ndarray | None = None,
    label: str | None = None,
) -> None:
    """The data as open markers (a colour per test, a marker per repeat), suspicious ones ringed."""
    if dataset is not None:
        test, repeat = dataset.test, dataset.repeat
    for group in data_groups(test, repeat, np.asarray(x).size):
        name = group.label
        if label is not None:
            name = label + ("" if group.label == "data" else f" ({group.label})")
        ax.plot(
            x[group.index],
            y[group.index],
            marker=group.marker,
            mec=group.color,
            label=name if legend else None,
            **_POINT,
        )
    if highlight:
        note = (highlight_note or "suspicious point") if legend else None
        ax.plot(x[highlight], y[highlight], label=note, **_RING)


def _draw_unloading(ax: Axes, x: np.ndarray, y: np.ndarray) -> None:
    """Unloading readings as grey triangles: shown, not fitted (no hysteresis in the model)."""
    ax.plot(
        x,
        y,
        ls="none",
        marker="^",
        ms=5,
        mfc="none",
        mec="0.45",
        mew=1.0,
        label="unloading (not fitted)",
        zorder=4,
    )


def data_limits(values: np.ndarray, *, beyond: float = 0.0) -> tuple[float, float]:
    """Axis limits that follow ``values``: their range plus a margin (and ``beyond`` more above).

    The axis starts at zero when the data start within a third of their span of it.
    """
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    lo, hi = float(values.min()), float(values.max())
    span = hi - lo if hi > lo else max(abs(hi), 1e-300)
    top = hi + (beyond + MARGIN) * span
    bottom = lo - MARGIN * span
    if 0.0 <= lo < span / 3.0 or (bottom < 0.0 <= lo):
        bottom = 0.0
    return bottom, top


def _frame(ax: Axes, x_data, y_data, x_curve: np.ndarray, y_curves: Sequence[np.ndarray]) -> None:
    """Limit the axes to the data, the extrapolated share and the bands visible over them."""
    x_lo, x_hi = data_limits(x_data, beyond=EXTRAPOLATED_SHARE)
    visible = (x_curve >= x_lo) & (x_curve <= x_hi)
    band = np.concatenate([np.asarray(c, dtype=float)[visible] for c in y_curves])
    ax.set_xlim(x_lo, x_hi)
    ax.set_ylim(*data_limits(np.concatenate([np.asarray(y_data, dtype=float), band])))


def _label_depths(ax: Axes, x: np.ndarray, y: np.ndarray, U: np.ndarray) -> None:
    """Label a depth's first point with its displacement, leaving out labels that would overlap."""
    _, first = np.unique(np.asarray(U), return_index=True)
    to_axes = ax.transData + ax.transAxes.inverted()
    placed: list[np.ndarray] = []
    for i in sorted(first, key=lambda k: U[k]):
        at = to_axes.transform((x[i], y[i]))
        if any(abs(at[0] - p[0]) < 0.11 and abs(at[1] - p[1]) < 0.05 for p in placed):
            continue
        placed.append(at)
        ax.annotate(
            f"{U[i] * units.TO_UM:g} {MICRO}m",
            (x[i], y[i]),
            xytext=(7, -11),
            textcoords="offset points",
            fontsize=8,
            zorder=6,
        )


def _finish(ax: Axes, xlabel: str, ylabel: str, title: str | None) -> None:
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title)
    # Below the axes: inside, the legend would cover bands or data, whatever the corner.
    ax.legend(
        loc="upper center",
        bbox_to_anchor=(0.5, -0.14),
        ncols=3,
        fontsize=8,
        frameon=False,
        columnspacing=1.2,
    )


def _reference_line(ax: Axes, x: np.ndarray, y: np.ndarray, label: str | None) -> None:
    """A deterministic reference curve (e.g. the paper's fit) as a dash-dot line."""
    ax.plot(x, y, color=ROLE_COLORS["paper"], lw=1.4, ls="-.", label=label or "reference")


def _mark_extrapolation(ax: Axes, x_last: float) -> None:
    """Shade the axes beyond the largest measured value: there the curve is extrapolated."""
    right = ax.get_xlim()[1]
    if right <= x_last:
        return
    ax.axvspan(x_last, right, color="#eeeeee", lw=0, zorder=0.5, label="extrapolated (no data)")
    ax.axvline(x_last, color=ROLE_COLORS["reference"], ls=":", lw=1.0, zorder=4)
    ax.annotate(
        "extrapolated \u2192",
        (x_last, 1.0),
        xycoords=("data", "axes fraction"),
        xytext=(4, -4),
        textcoords="offset points",
        ha="left",
        va="top",
        fontsize=8,
        color=ROLE_COLORS["reference"],
    )


@styled
def dC_force_bands(
    mean: predict.FixedForceBands,
    observed: predict.FixedForceBands,
    *,
    dataset: Dataset | None = None,
    reference: Reference = None,
    reference_label: str | None = None,
    highlight: Highlight = None,
    highlight_note: str | None = None,
    title: str | None = None,
    ax: Axes | None = None,
    unloading: Dataset | None = None,
) -> Figure:
    """Capacitance decrease against applied force: the calibration curve (cf. Fig. 11).

    ``mean``, ``observed``: ``C - C0`` (F) on the force grid ``mean.F`` (N);
    ``reference``: ``(F in N, C - C0 in F)``; ``highlight``: indices to ring (or
    ``{"F": indices}``). With a dataset and no ``ax``, a lower panel shows the bands
    and data minus the posterior median.
    """
    if dataset is not None and (dataset.F is None or dataset.dC is None):
        raise ValueError(f"{dataset.name}: the dC-force figure needs both F and dC data")
    low = None
    if ax is None and dataset is not None:
        fig, (ax, low) = new_figure(
            (6.6, 6.6), 2, 1, sharex=True, gridspec_kw={"height_ratios": [3.0, 1.3]}
        )
    else:
        fig, ax = _figure_and_axes(ax, (6.6, 5.4))
    F_grid = np.asarray(mean.F, dtype=float)
    shown_mean = units.shown("dC", mean.quantiles)
    shown_observed = units.shown("dC", observed.quantiles)
    curve = None
    if reference is not None:
        F_r, dC_r = (np.asarray(v, dtype=float) for v in reference)
        keep = F_r <= F_grid[-1]
        curve = (F_r[keep], units.shown("dC", dC_r[keep]))
    unloading_points = None
    if unloading is not None and unloading.F is not None and unloading.dC is not None:
        unloading_points = (unloading.F, units.shown("dC", unloading.dC))
    points = None
    if dataset is not None:
        assert dataset.F is not None and dataset.dC is not None  # checked above
        x, y = dataset.F, units.shown("dC", dataset.dC)
        ringed = _indices(highlight, dataset.n, "F")
        points = (x, y, dataset, ringed, highlight_note)
    bands = (shown_mean, shown_observed, mean.probs)
    _draw_curves(ax, F_grid, *bands, curve, reference_label, unloading_points, points)
    if dataset is not None:
        _label_depths(ax, x, y, dataset.U)
        if low is not None:
            _draw_about_median(low, F_grid, *bands, x, y, dataset, ringed)
    else:
        ax.set_xlim(0.0, float(F_grid[-1]) * 1.02)
        ax.set_ylim(bottom=0.0)
    _finish(ax, FORCE_LABEL if low is None else "", CAPACITANCE_LABEL, title)
    if low is not None:
        low.set_xlabel(FORCE_LABEL)
        # The legend below the lower panel, where it hides nothing.
        legend = ax.get_legend()
        if legend is not None:
            legend.remove()
        figure_legend(fig, [ax, low], ncols=3, loc="outside lower center")
    return fig


def _draw_curves(
    ax: Axes,
    x: np.ndarray,
    mean: np.ndarray,
    observed: np.ndarray,
    probs: np.ndarray,
    reference: Reference,
    reference_label: str | None,
    unloading: Reference,
    points: tuple[np.ndarray, np.ndarray, Dataset, list[int], str | None] | None,
) -> None:
    """The bands, a reference curve, unloading points and the data, the axes framing them."""
    _draw_bands(ax, x, mean, observed, probs)
    if reference is not None:
        _reference_line(ax, *reference, reference_label)
    if unloading is not None:
        _draw_unloading(ax, *unloading)
    if points is None:
        return
    xd, yd, dataset, ringed, note = points
    _draw_data(ax, xd, yd, dataset, ringed, note)
    _frame(ax, xd, yd, x, [_at(observed, probs, p) for p in (0.05, 0.95)])
    if unloading is not None:
        contain_points(ax, *unloading)
    contain_points(ax, xd, yd)
    _mark_extrapolation(ax, float(np.max(xd)))


def _draw_about_median(
    ax: Axes,
    F_grid: np.ndarray,
    mean: np.ndarray,
    observed: np.ndarray,
    probs: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    dataset: Dataset,
    highlight: list[int],
) -> None:
    """The bands and the data minus the posterior median curve (the lower panel)."""
    median = _at(mean, probs, 0.5)
    _draw_bands(ax, F_grid, mean - median, observed - median, probs, legend=False)
    offset = y - np.interp(x, F_grid, median)
    _draw_data(ax, x, offset, dataset, highlight, None, legend=False)
    ax.axhline(0.0, color=ROLE_COLORS["reference"], lw=0.8)
    x_lo, x_hi = ax.get_xlim()
    visible = (F_grid >= x_lo) & (F_grid <= x_hi)
    edges = [_at(observed, probs, p)[visible] - median[visible] for p in (0.05, 0.95)]
    # Room for the ring of a suspicious point at the edge.
    top = float(np.nanmax(np.abs(np.concatenate([offset, *edges])))) * 1.2
    ax.set_ylim(-top, top)
    ax.axvspan(float(np.max(x)), x_hi, color="#eeeeee", lw=0, zorder=0.5)
    ax.set_ylabel("minus median (fF)")


def _displacement_figure(
    observable: str,
    bands: predict.DisplacementBands,
    *,
    dataset: Dataset | None = None,
    reference: Reference = None,
    reference_label: str | None = None,
    highlight: Highlight = None,
    highlight_note: str | None = None,
    title: str | None = None,
    ax: Axes | None = None,
) -> Figure:
    fig, ax = _figure_and_axes(ax, (6.6, 5.4))
    mean = bands.F_mean if observable == "F" else bands.dC_mean
    observed = units.shown(observable, bands.F_obs if observable == "F" else bands.dC_obs)
    x = bands.U * units.TO_UM
    curve = None
    if reference is not None:
        U_r, y_r = (np.asarray(v, dtype=float) for v in reference)
        curve = (U_r * units.TO_UM, units.shown(observable, y_r))
    unloading = None if dataset is None else dataset.unloading
    unloading_points = None
    if unloading is not None and getattr(unloading, observable) is not None:
        y_unloading = units.shown(observable, getattr(unloading, observable))
        unloading_points = (unloading.U * units.TO_UM, y_unloading)
    points = None
    if dataset is not None:
        values = dataset.F if observable == "F" else dataset.dC
        if values is None:
            raise ValueError(f"{dataset.name}: no {observable} data to overlay")
        xd, yd = dataset.U * units.TO_UM, units.shown(observable, values)
        points = (xd, yd, dataset, _indices(highlight, dataset.n, observable), highlight_note)
    shown_mean = units.shown(observable, mean)
    _draw_curves(
        ax, x, shown_mean, observed, bands.probs, curve, reference_label, unloading_points, points
    )
    if dataset is None:
        ax.set_xlim(left=0.0)
        ax.set_ylim(bottom=0.0)
    ylabel = "contact force F (N)" if observable == "F" else CAPACITANCE_LABEL
    _finish(ax, DISPLACEMENT_LABEL, ylabel, title)
    return fig


@styled
def force_displacement_bands(bands: predict.DisplacementBands, **options: Any) -> Figure:
    """Contact force against displacement (eq. 10, cf. Fig. 10) with posterior bands.

    The options are :func:`dC_force_bands`'s but ``unloading`` (the dataset's own is
    drawn); ``reference`` is ``(U in m, F in N)``.
    """
    return _displacement_figure("F", bands, **options)


@styled
def dC_displacement_bands(bands: predict.DisplacementBands, **options: Any) -> Figure:
    """Capacitance decrease ``C0 - C`` against displacement (eq. 12) with posterior bands.

    As :func:`force_displacement_bands`; ``reference`` is ``(U in m, C - C0 in F)``.
    """
    return _displacement_figure("dC", bands, **options)


@styled
def residual_plot(
    panels: Sequence[predict.ResidualBands],
    *,
    highlight: Highlight = None,
    highlight_note: str | None = None,
    fig: Figure | None = None,
    test: np.ndarray | None = None,
    repeat: np.ndarray | None = None,
) -> Figure:
    """Residual of each observation with the 50% and 90% intervals of a new one, a panel each.

    Residual: observation minus the posterior median of the mean curve at its
    displacement; ``panels`` hold the probabilities 0.05, 0.25, 0.75 and 0.95.
    """
    if fig is None:
        fig, axes = new_figure((6.6, 2.5 * len(panels) + 0.9), len(panels), 1, sharex=True)
    else:
        axes = fig.subplots(len(panels), 1, sharex=True, squeeze=True)
    axes = np.atleast_1d(axes)
    for ax, panel in zip(axes, panels, strict=True):
        name = panel.observable
        # C0 - C = -(C - C0): the quantile p of the one is minus the 1 - p of the other.
        q05, q25, q75, q95 = sorted(
            (units.shown(name, panel.quantile(p)) for p in (0.05, 0.25, 0.75, 0.95)),
            key=lambda edge: float(np.nanmean(edge)),
        )
        x = panel.U * units.TO_UM
        color = ROLE_COLORS["observation"]
        ax.axhline(0.0, color=ROLE_COLORS["reference"], lw=0.8)
        ax.vlines(x, q05, q95, color=color, lw=1.5, label="new observation, 90%")
        ax.vlines(x, q25, q75, color=color, lw=6.0, label="new observation, 50%")
        _draw_data(
            ax,
            x,
            units.shown(name, panel.residual),
            None,
            _indices(highlight, x.size, name),
            highlight_note,
            test=test,
            repeat=repeat,
            label="observed \u2212 posterior median",
        )
        quantity = "force F" if name == "F" else "C0 \u2212 C"
        ax.set_ylabel(f"residual of {quantity} ({units.SHOWN_UNITS[name]})")
        ax.margins(y=0.12)  # room for the ring of a point at the edge
    figure_legend(fig, axes, ncols=2)
    axes[-1].set_xlabel(DISPLACEMENT_LABEL)
    return fig


@styled
def read_back_plot(
    F_measured: np.ndarray,
    median: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    *,
    test: np.ndarray | None = None,
    repeat: np.ndarray | None = None,
    highlight: Sequence[int] = (),
    highlight_note: str | None = None,
    fig: Figure | None = None,
) -> Figure:
    """The accuracy of a force read from a capacitance reading, at the calibration's readings.

    Left: the width of each read-back's 90% interval against the measured force (N).
    Right: measured minus read-back median, with the 90% interval around it.
    """
    F, med, lo, hi = (np.asarray(v, dtype=float) for v in (F_measured, median, lower, upper))
    if fig is None:
        fig, axes = new_figure((8.8, 3.6), 1, 2)
    else:
        axes = fig.subplots(1, 2, squeeze=True)
    width_ax, diff_ax = axes
    width, diff = hi - lo, F - med
    for ax in axes:
        ax.set_xlim(*data_limits(F))
        ax.set_xlabel("measured force F (N)")
    diff_ax.axhline(0.0, color=ROLE_COLORS["reference"], lw=0.8)
    diff_ax.vlines(
        F, lo - med, hi - med, color=ROLE_COLORS["observation"], lw=1.5, label="read-back, 90%"
    )
    for group in data_groups(test, repeat, F.size):
        i, style = group.index, {"marker": group.marker, "mec": group.color, **_POINT}
        width_ax.plot(F[i], width[i], label=group.label, **style)
        diff_ax.plot(F[i], diff[i], **style)
    chosen = list(highlight)
    if chosen:
        width_ax.plot(F[chosen], width[chosen], label=highlight_note or "suspicious point", **_RING)
        diff_ax.plot(F[chosen], diff[chosen], **_RING)
    width_ax.set_ylim(*data_limits(np.concatenate([[0.0], width])))
    width_ax.set_ylabel("read-back 90% interval width (N)")
    top = float(np.nanmax(np.abs(np.concatenate([diff, lo - med, hi - med])))) * (1 + 2 * MARGIN)
    diff_ax.set_ylim(-top, top)
    diff_ax.set_ylabel("measured \u2212 read-back median (N)")
    figure_legend(fig, axes, ncols=4)
    return fig
