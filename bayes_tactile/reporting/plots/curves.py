"""Figures of the sensor's response: posterior bands against force and displacement.

Each function takes posterior draws (a mapping ``name -> ndarray, shape (ndraws,)``,
SI units, see :mod:`bayes_tactile.predict.core`), draws on ``ax`` (or a new Figure) and
returns the Figure; none writes a file. Capacitance is shown as the decrease
``C0 - C`` in femtofarads, the positive number Table 1 lists (eq. 12 gives
``C - C0 < 0``, docs/paper.md §4). Bands are central intervals, 50% (darker) and
90% (lighter): of the mean curve in blue, and of a new reading in orange with
dashed edges. The fills are opaque tints, so where bands overlap they keep the
colours their legend shows; a new reading's band always contains the mean's.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from bayes_tactile.data.dataset import Dataset
from bayes_tactile.physics.design import SensorDesign
from bayes_tactile.predict import core as predict
from bayes_tactile.reporting.plots.style import (
    MICRO,
    ROLE_COLORS,
    figure_legend,
    new_figure,
    styled,
    tint,
)

__all__ = [
    "FORCE_LABEL",
    "DISPLACEMENT_LABEL",
    "CAPACITANCE_LABEL",
    "dC_force_bands",
    "force_displacement_bands",
    "dC_displacement_bands",
    "residual_plot",
]

FORCE_LABEL = "applied force F (N)"
DISPLACEMENT_LABEL = f"punch displacement U ({MICRO}m)"
CAPACITANCE_LABEL = "capacitance decrease C0 \u2212 C (fF)"

_TO_FF = -1e15  # C - C0 in farads -> C0 - C in femtofarads
_TO_UM = 1e6

Highlight = int | Sequence[int] | Mapping[str, int | Sequence[int]] | None


def _figure_and_axes(ax: Axes | None, figsize: tuple[float, float]) -> tuple[Figure, Axes]:
    if ax is None:
        fig, ax = new_figure(figsize)
        return fig, ax
    return ax.get_figure(root=True), ax


def _indices(highlight: Highlight, n: int, observable: str | None = None) -> list[int]:
    """Return the indices to ring; a mapping gives them per observable (``{"F": 2}``)."""
    if isinstance(highlight, Mapping):
        highlight = highlight.get(observable) if observable is not None else None
    if highlight is None:
        return []
    chosen = [int(highlight)] if np.ndim(highlight) == 0 else [int(i) for i in highlight]
    for i in chosen:
        if not -n <= i < n:
            raise IndexError(f"highlight index {i} is out of range for {n} data points")
    return sorted({i % n for i in chosen})


def _at(quantiles: np.ndarray, probs: np.ndarray, p: float) -> np.ndarray:
    return quantiles[predict._prob_index(np.asarray(probs), p)]


def _draw_bands(
    ax: Axes,
    x: np.ndarray,
    mean: np.ndarray,
    observed: np.ndarray,
    probs: np.ndarray,
    legend: bool = True,
) -> None:
    """Draw the bands of the mean curve (fills) and of a new reading (lines on top).

    The new reading's band contains the mean's; drawn as a fill it would hide under
    it wherever parameter uncertainty dominates, so its edges are lines drawn last
    (dashed: 90%, dotted: 50%) over a pale fill of its 90% band.
    """
    obs, mu = ROLE_COLORS["observation"], ROLE_COLORS["mean"]

    def label(text: str) -> str | None:
        return text if legend else None

    ax.fill_between(
        x, _at(observed, probs, 0.05), _at(observed, probs, 0.95), color=tint(obs, 0.3), lw=0
    )
    ax.fill_between(
        x,
        _at(mean, probs, 0.05),
        _at(mean, probs, 0.95),
        color=tint(mu, 0.35),
        lw=0,
        label=label("mean curve, 90%"),
    )
    ax.fill_between(
        x,
        _at(mean, probs, 0.25),
        _at(mean, probs, 0.75),
        color=tint(mu, 0.65),
        lw=0,
        label=label("mean curve, 50%"),
    )
    ax.plot(x, _at(mean, probs, 0.5), color=mu, lw=1.6, label=label("posterior median"))
    for p, style, text in ((0.05, "--", "new reading, 90%"), (0.25, ":", "new reading, 50%")):
        for q, name in ((p, text), (1.0 - p, None)):
            ax.plot(
                x,
                _at(observed, probs, q),
                color=obs,
                lw=1.3,
                ls=style,
                label=label(name) if name else None,
            )


def _draw_data(
    ax: Axes,
    x: np.ndarray,
    y: np.ndarray,
    U: np.ndarray | None,
    highlight: list[int],
    highlight_note: str | None,
    legend: bool = True,
) -> None:
    """Draw the data as open circles, optionally labelled with their displacement ``U``."""
    ax.plot(
        x,
        y,
        ls="none",
        marker="o",
        ms=6,
        mfc="white",
        mec=ROLE_COLORS["data"],
        mew=1.5,
        label="data" if legend else None,
        zorder=5,
    )
    if U is not None:
        for xi, yi, Ui in zip(x, y, U, strict=True):
            ax.annotate(
                f"{Ui * _TO_UM:g} {MICRO}m",
                (xi, yi),
                xytext=(7, -11),
                textcoords="offset points",
                fontsize=8,
                zorder=6,
            )
    if highlight:
        ax.plot(
            x[highlight],
            y[highlight],
            ls="none",
            marker="o",
            ms=13,
            mfc="none",
            mec=ROLE_COLORS["highlight"],
            mew=2.0,
            zorder=6,
            label=(highlight_note or "suspicious point") if legend else None,
        )


def _paper_label(paper: Mapping[str, float]) -> str:
    mu0 = predict.mu0_draws(paper)[0]
    parts = [f"\u03bc0 = {mu0 / 1e3:.1f} kPa"]
    if "q" in paper:
        parts.append(f"q = {float(np.ravel(paper['q'])[0]):.4g}")
    if "gamma" in paper:
        parts.append(f"\u03b3 = {float(np.ravel(paper['gamma'])[0]):.4g}")
    return "paper's fit:\n" + ", ".join(parts)


def _finish(ax: Axes, xlabel: str, ylabel: str, title: str | None) -> None:
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_xlim(left=0.0)
    ax.set_ylim(bottom=0.0)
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


def _mark_extrapolation(ax: Axes, x_last: float) -> None:
    """Draw a dotted line at the largest measured value; beyond it is extrapolation."""
    ax.axvline(x_last, color=ROLE_COLORS["reference"], ls=":", lw=1.0, zorder=4)
    ax.annotate(
        "beyond the data \u2192",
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
    draws: Mapping[str, Any],
    design: SensorDesign,
    rng: np.random.Generator,
    *,
    dataset: Dataset | None = None,
    likelihood: Any = None,
    U_max: float | None = None,
    F_max: float | None = None,
    paper: Mapping[str, float] | None = predict.PAPER_PARAMETERS,
    highlight: Highlight = None,
    highlight_note: str | None = None,
    n_force: int = 300,
    title: str | None = None,
    ax: Axes | None = None,
) -> Figure:
    """Capacitance decrease against applied force: the calibration curve (cf. Fig. 11).

    Bands at fixed force (:func:`bayes_tactile.predict.core.dC_bands_at_fixed_force`) of
    the mean curve and of a new reading, the data labelled with their displacement,
    the paper's deterministic curve and optionally a ringed data point. The reading's
    band is at a known force; a data point also carries force noise, so it may sit
    off the band horizontally (Table 1's 90 um point does).

    Parameters
    ----------
    draws : mapping of str to ndarray, shape (ndraws,)
        ``mu0``, ``q`` (or ``q_eps_r``), ``gamma`` and the capacitance noise.
    design : SensorDesign
    rng : numpy.random.Generator
        For the new readings.
    dataset : Dataset, optional
        Points ``(F, C0 - C)`` to overlay (needs both columns).
    likelihood : optional
        Noise model, see :func:`bayes_tactile.predict.core.noise_parameters`.
    U_max : float, metres, optional
        Largest displacement of the curves, default ``0.5 H`` (the paper's range).
    F_max : float, newtons, optional
        Right end of the force axis. Default: twice the largest measured force when
        data are given (the measured range and as much extrapolation), else the
        whole range; ``numpy.inf`` shows everything up to ``U_max`` (Fig. 11's range).
        The bands stop where fewer than 99.5% of the draws reach.
    paper : mapping, optional
        Parameters of the overlaid deterministic curve (default the paper's fit);
        None omits it.
    highlight : int, sequence of int, or mapping, optional
        Indices of data points to ring (e.g. a suspicious one); a mapping
        ``{"F": 2}`` is read for the force.
    highlight_note : str, optional
        Legend text of the ring.
    n_force : int
        Points of the force grid.
    title : str, optional
    ax : matplotlib Axes, optional

    Returns
    -------
    Figure
    """
    fig, ax = _figure_and_axes(ax, (6.6, 5.4))
    U = predict.default_U_grid(design, U_max, n=400)
    F, _ = predict.curves(draws, design, U)
    if dataset is not None and (dataset.F is None or dataset.dC is None):
        raise ValueError(f"{dataset.name}: the dC-force figure needs both F and dC data")
    if F_max is None:
        F_max = 2.0 * float(dataset.F.max()) if dataset is not None else np.inf
    # Where at least 99.5% of the draws reach, so every band point has >= 99% coverage.
    F_lo = float(np.quantile(F[:, 0], 0.995))
    F_hi = min(float(np.quantile(F[:, -1], 0.005)), float(F_max))
    F_grid = np.linspace(F_lo, F_hi, n_force)
    mean, observed = predict.dC_bands_at_fixed_force(
        draws, design, F_grid, rng, likelihood, U_grid=U, min_coverage=0.99
    )
    _draw_bands(ax, F_grid, mean.quantiles * _TO_FF, observed.quantiles * _TO_FF, mean.probs)
    if paper is not None:
        F_p, dC_p = predict.curves(paper, design, U)
        keep = F_p[0] <= F_hi
        ax.plot(
            F_p[0][keep],
            dC_p[0][keep] * _TO_FF,
            color=ROLE_COLORS["paper"],
            lw=1.4,
            ls="-.",
            label=_paper_label(paper),
        )
    if dataset is not None:
        _draw_data(
            ax,
            dataset.F,
            dataset.dC * _TO_FF,
            dataset.U,
            _indices(highlight, dataset.n, "F"),
            highlight_note,
        )
    _finish(ax, FORCE_LABEL, CAPACITANCE_LABEL, title)
    ax.set_xlim(0.0, F_hi * 1.02)
    if dataset is not None:
        _mark_extrapolation(ax, float(dataset.F.max()))
    return fig


def _displacement_figure(
    observable: str,
    draws: Mapping[str, Any],
    design: SensorDesign,
    rng: np.random.Generator,
    dataset: Dataset | None,
    likelihood: Any,
    U_max: float | None,
    paper: Mapping[str, float] | None,
    highlight: Highlight,
    highlight_note: str | None,
    title: str | None,
    ax: Axes | None,
) -> Figure:
    fig, ax = _figure_and_axes(ax, (6.6, 5.4))
    U = predict.default_U_grid(design, U_max, n=300)
    result = predict.displacement_bands(draws, design, U, rng, likelihood)
    scale = 1.0 if observable == "F" else _TO_FF
    mean = result.F_mean if observable == "F" else result.dC_mean
    observed = result.F_obs if observable == "F" else result.dC_obs
    x = U * _TO_UM
    _draw_bands(ax, x, mean * scale, observed * scale, result.probs)
    if paper is not None:
        curve = predict.curves(paper, design, U)[0 if observable == "F" else 1]
        ax.plot(
            x,
            curve[0] * scale,
            color=ROLE_COLORS["paper"],
            lw=1.4,
            ls="-.",
            label=_paper_label(paper),
        )
    if dataset is not None:
        values = dataset.F if observable == "F" else dataset.dC
        if values is None:
            raise ValueError(f"{dataset.name}: no {observable} data to overlay")
        _draw_data(
            ax,
            dataset.U * _TO_UM,
            values * scale,
            None,
            _indices(highlight, dataset.n, observable),
            highlight_note,
        )
    ylabel = "contact force F (N)" if observable == "F" else CAPACITANCE_LABEL
    _finish(ax, DISPLACEMENT_LABEL, ylabel, title)
    if dataset is not None:
        _mark_extrapolation(ax, float(dataset.U.max() * _TO_UM))
    return fig


@styled
def force_displacement_bands(
    draws: Mapping[str, Any],
    design: SensorDesign,
    rng: np.random.Generator,
    *,
    dataset: Dataset | None = None,
    likelihood: Any = None,
    U_max: float | None = None,
    paper: Mapping[str, float] | None = predict.PAPER_PARAMETERS,
    highlight: Highlight = None,
    highlight_note: str | None = None,
    title: str | None = None,
    ax: Axes | None = None,
) -> Figure:
    """Contact force against displacement (eq. 10, cf. Fig. 10) with posterior bands.

    Parameters are those of :func:`dC_force_bands`; the draws need ``mu0`` (or
    ``C1``, ``C2``), ``q``, ``gamma`` and both noise models.

    Returns
    -------
    Figure
    """
    return _displacement_figure(
        "F",
        draws,
        design,
        rng,
        dataset,
        likelihood,
        U_max,
        paper,
        highlight,
        highlight_note,
        title,
        ax,
    )


@styled
def dC_displacement_bands(
    draws: Mapping[str, Any],
    design: SensorDesign,
    rng: np.random.Generator,
    *,
    dataset: Dataset | None = None,
    likelihood: Any = None,
    U_max: float | None = None,
    paper: Mapping[str, float] | None = predict.PAPER_PARAMETERS,
    highlight: Highlight = None,
    highlight_note: str | None = None,
    title: str | None = None,
    ax: Axes | None = None,
) -> Figure:
    """Capacitance decrease ``C0 - C`` against displacement (eq. 12) with posterior bands.

    Parameters are those of :func:`force_displacement_bands`.

    Returns
    -------
    Figure
    """
    return _displacement_figure(
        "dC",
        draws,
        design,
        rng,
        dataset,
        likelihood,
        U_max,
        paper,
        highlight,
        highlight_note,
        title,
        ax,
    )


@styled
def residual_plot(
    draws: Mapping[str, Any],
    design: SensorDesign,
    dataset: Dataset,
    rng: np.random.Generator,
    *,
    likelihood: Any = None,
    highlight: Highlight = None,
    highlight_note: str | None = None,
    fig: Figure | None = None,
) -> Figure:
    """Residual of each observation with the posterior predictive interval of a new one.

    Residual = observation minus the posterior median of the mean curve at its
    displacement; the bars are the 50% (thick) and 90% (thin) central intervals of
    a new observation minus the same median. A point outside its thin bar is
    unusual under the fitted model. One panel per observable; the capacitance is
    shown as ``C0 - C``.

    Parameters
    ----------
    draws : mapping of str to ndarray, shape (ndraws,)
    design : SensorDesign
    dataset : Dataset
    rng : numpy.random.Generator
    likelihood : optional
        See :func:`bayes_tactile.predict.core.noise_parameters`.
    highlight : int, sequence of int, or mapping, optional
        Points to ring in every panel, or per observable (``{"F": 2}``).
    highlight_note : str, optional
    fig : Figure, optional
        An empty figure to draw into.

    Returns
    -------
    Figure
    """
    observables = dataset.observables()
    if fig is None:
        fig, axes = new_figure(
            (6.6, 2.5 * len(observables) + 0.9), len(observables), 1, sharex=True
        )
    else:
        axes = fig.subplots(len(observables), 1, sharex=True, squeeze=True)
    axes = np.atleast_1d(axes)
    F, dC = predict.curves(draws, design, dataset.U)
    x = dataset.U * _TO_UM
    for ax, name in zip(axes, observables, strict=True):
        mean = F if name == "F" else dC
        scale, unit = (1.0, "N") if name == "F" else (_TO_FF, "fF")
        noise, sigma, nu = predict.noise_parameters(draws, name, likelihood)
        new = predict.observation_noise(rng, mean, noise.family, noise.noise, sigma, nu)
        centre = np.median(mean, axis=0)
        q05, q25, q75, q95 = np.quantile((new - centre) * scale, [0.05, 0.25, 0.75, 0.95], axis=0)
        residual = (getattr(dataset, name) - centre) * scale
        ax.axhline(0.0, color=ROLE_COLORS["reference"], lw=0.8)
        ax.vlines(
            x, q05, q95, color=ROLE_COLORS["observation"], lw=1.5, label="new observation, 90%"
        )
        ax.vlines(
            x, q25, q75, color=ROLE_COLORS["observation"], lw=6.0, label="new observation, 50%"
        )
        ax.plot(
            x,
            residual,
            ls="none",
            marker="o",
            ms=6,
            mfc="white",
            mec=ROLE_COLORS["data"],
            mew=1.5,
            label="observed \u2212 posterior median",
            zorder=5,
        )
        chosen = _indices(highlight, dataset.n, name)
        if chosen:
            ax.plot(
                x[chosen],
                residual[chosen],
                ls="none",
                marker="o",
                ms=13,
                mfc="none",
                mec=ROLE_COLORS["highlight"],
                mew=2.0,
                label=highlight_note or "suspicious point",
                zorder=6,
            )
        quantity = "force F" if name == "F" else "C0 \u2212 C"
        ax.set_ylabel(f"residual of {quantity} ({unit})")
        ax.margins(y=0.12)  # room for the ring of a point at the edge
    figure_legend(fig, axes, ncols=2)
    axes[-1].set_xlabel(DISPLACEMENT_LABEL)
    return fig
