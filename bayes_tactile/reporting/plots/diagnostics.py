"""Sampler diagnostics figures: walker traces, autocorrelation times, Pareto k."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib import patheffects, ticker
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from numpy.typing import ArrayLike

from bayes_tactile.reporting.plots.style import (
    PALETTE,
    ROLE_COLORS,
    figure_legend,
    figure_of,
    new_figure,
    parameter_label,
    parameter_scale,
    parameter_symbol,
    styled,
)


def _as_ensembles(chains: np.ndarray | Sequence[np.ndarray]) -> list[np.ndarray]:
    if isinstance(chains, np.ndarray):
        chains = [chains]
    ensembles = [np.asarray(c, dtype=float) for c in chains]
    if not ensembles:
        raise ValueError("no chains given")
    for i, c in enumerate(ensembles):
        if c.ndim != 3:
            raise ValueError(
                f"ensemble {i} has shape {c.shape}; expected (nsteps, nwalkers, ndim) "
                "as from emcee's get_chain()"
            )
        if c.shape[2] != ensembles[0].shape[2]:
            raise ValueError(
                f"ensemble {i} has {c.shape[2]} parameters, ensemble 0 has {ensembles[0].shape[2]}"
            )
    return ensembles


#: z-order of the walker lines; in a PDF they and what lies below are one raster image.
_WALKER_ZORDER = 1.0


@styled
def trace_plot(
    chains: np.ndarray | Sequence[np.ndarray],
    names: Sequence[str],
    *,
    burn_in: int = 0,
    max_walkers: int = 8,
    stride: int = 1,
    fig: Figure | None = None,
) -> Figure:
    """Walker traces, one panel per parameter, one colour per ensemble.

    ``chains``: one array (nsteps, nwalkers, ndim) per ensemble, SI. At most
    ``max_walkers`` walkers are thin lines, the ensemble's median a thick one; the
    burn-in is shaded; ``stride``: the chains hold every stride-th step.
    """
    if isinstance(stride, bool) or int(stride) != stride or stride < 1:
        raise ValueError(f"stride = {stride!r}: must be a positive integer")
    ensembles = _as_ensembles(chains)
    ndim = ensembles[0].shape[2]
    if len(names) != ndim:
        raise ValueError(f"{len(names)} names for {ndim} parameters")
    if fig is None:
        fig, axes = new_figure((7.0, 1.35 * ndim + 0.8), ndim, 1, sharex=True)
    else:
        axes = fig.subplots(ndim, 1, sharex=True, squeeze=True)
    axes = np.atleast_1d(axes)
    for j, (ax, name) in enumerate(zip(axes, names, strict=True)):
        scale = parameter_scale(name)
        if burn_in > 0:
            ax.axvspan(
                0,
                burn_in,
                color="#bbbbbb",
                alpha=0.3,
                lw=0,
                label="burn-in (discarded)" if j == 0 else None,
            )
        # All walkers first, then each ensemble's median on top with a white halo.
        for e, chain in enumerate(ensembles):
            steps = np.arange(chain.shape[0]) * stride
            chosen = np.linspace(0, chain.shape[1] - 1, min(max_walkers, chain.shape[1]))
            segments = [
                np.column_stack([steps, chain[:, w, j] * scale])
                for w in np.unique(chosen.astype(int))
            ]
            walkers = LineCollection(
                segments,
                colors=PALETTE[e % len(PALETTE)],
                linewidths=0.5,
                alpha=0.3,
                # Thousands of walker segments: raster in a PDF (megabytes as vectors).
                zorder=_WALKER_ZORDER,
            )
            walkers.set_in_layout(False)
            ax.add_collection(walkers)
        for e, chain in enumerate(ensembles):
            label = f"ensemble {e + 1}" if j == 0 else None
            ax.plot(
                np.arange(chain.shape[0]) * stride,
                np.median(chain[:, :, j], axis=1) * scale,
                color=PALETTE[e % len(PALETTE)],
                lw=1.4,
                label=label,
                path_effects=[patheffects.withStroke(linewidth=3.0, foreground="white")],
            )
        ax.set_rasterization_zorder(_WALKER_ZORDER + 0.5)
        ax.autoscale_view()
        ax.set_ylabel(parameter_label(name))
    axes[-1].set_xlabel("step")
    axes[-1].set_xlim(0, (max(c.shape[0] for c in ensembles) - 1) * stride)
    figure_legend(fig, axes, ncols=min(len(ensembles) + 1, 6))
    return fig


def _minor_label(value: float, _position: int) -> str:
    """Label the minor ticks 2, 3, 5 of each decade (and their multiples), not the rest."""
    mantissa = value / 10 ** np.floor(np.log10(value))
    return f"{value:g}" if round(mantissa) in (2, 3, 5) else ""


@styled
def tau_plot(
    N: np.ndarray,
    tau: np.ndarray,
    names: Sequence[str] | None = None,
    *,
    ax: Axes | None = None,
) -> Figure:
    """Autocorrelation time estimates ``tau`` (m, ndim) against chain length ``N`` (m,).

    An estimate is trustworthy below the ``N / 50`` line (emcee's rule of thumb).
    """
    N = np.asarray(N, dtype=float)
    tau = np.asarray(tau, dtype=float)
    if tau.ndim == 1:
        tau = tau[:, None]
    if N.ndim != 1 or tau.shape[0] != N.size:
        raise ValueError(f"N {N.shape} and tau {tau.shape} must have the same length")
    if np.any(N <= 0):
        raise ValueError("chain lengths N must be positive")
    names = list(names) if names is not None else [f"parameter {j}" for j in range(tau.shape[1])]
    if len(names) != tau.shape[1]:
        raise ValueError(f"{len(names)} names for {tau.shape[1]} parameters")
    if ax is None:
        fig, ax = new_figure((6.0, 4.2))
    else:
        fig = figure_of(ax)
    markers = "osD^vP*X"
    for j, name in enumerate(names):
        ax.plot(
            N,
            tau[:, j],
            marker=markers[j % len(markers)],
            ms=4,
            lw=1.2,
            label=parameter_symbol(name),
        )
    ax.plot(
        N,
        N / 50.0,
        color=ROLE_COLORS["reference"],
        ls="--",
        lw=1.2,
        label="N / 50: estimates below it are reliable",
    )
    ax.set_xscale("log")
    ax.set_yscale("log")
    # Plain numbers (20, 40, 60) instead of 2 x 10^1 on the log axes.
    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_formatter(ticker.FuncFormatter(lambda v, _: f"{v:g}"))
        axis.set_minor_formatter(ticker.FuncFormatter(_minor_label))
    ax.set_xlabel("chain length N (steps per walker)")
    ax.set_ylabel("autocorrelation time \u03c4 (steps)")
    ax.legend(loc="upper left", fontsize=7.5, ncols=2)
    return fig


#: Observations named on the axis of :func:`pareto_k_plot`; beyond, only those above the threshold.
PARETO_LABELLED = 40


@styled
def pareto_k_plot(
    khat: ArrayLike,
    labels: Sequence[str] | None = None,
    *,
    threshold: float = 0.7,
    ax: Axes | None = None,
) -> Figure:
    """Pareto shape ``k`` of each observation's PSIS-LOO weights, in ArviZ's categories.

    Good up to ``threshold``, bad up to 1, very bad above; ``labels`` name the
    observations (e.g. ``"F, 90 µm"``).
    """
    khat = np.asarray(khat, dtype=float)
    if khat.ndim != 1:
        raise ValueError(f"khat has shape {khat.shape}; expected (n,)")
    labels = list(labels) if labels is not None else [str(i) for i in range(khat.size)]
    if len(labels) != khat.size:
        raise ValueError(f"{len(labels)} labels for {khat.size} observations")
    labelled = khat.size <= PARETO_LABELLED
    if ax is None:
        width = 0.45 * khat.size + 2.0 if labelled else 9.0
        fig, ax = new_figure((max(4.5, width), 3.6))
    else:
        fig = figure_of(ax)
    x = np.arange(khat.size)
    classes = [
        (khat <= threshold, f"k \u2264 {threshold:.2f}: good", ROLE_COLORS["mean"], "o"),
        (
            (khat > threshold) & (khat <= 1.0),
            f"{threshold:.2f} < k \u2264 1: bad",
            ROLE_COLORS["observation"],
            "s",
        ),
        (khat > 1.0, "k > 1: very bad", ROLE_COLORS["highlight"], "^"),
    ]
    for mask, label, color, marker in classes:
        if mask.any():
            ax.plot(
                x[mask],
                khat[mask],
                ls="none",
                marker=marker,
                ms=7 if labelled else 4,
                color=color,
                label=label,
            )
    ax.axhline(threshold, color=ROLE_COLORS["observation"], ls="--", lw=1.0)
    ax.axhline(1.0, color=ROLE_COLORS["highlight"], ls="-.", lw=1.0)
    if labelled:
        ax.set_xticks(x, labels, rotation=45 if max(map(len, labels)) > 3 else 0, ha="right")
        ax.set_xlabel("observation")
    else:
        # Too many to name on the axis: numbered, and those beyond "good" named by
        # their label beside the point.
        ax.set_xlabel("observation (number, from 0)")
        for i in np.flatnonzero(khat > threshold)[:PARETO_LABELLED]:
            ax.annotate(
                labels[i], (x[i], khat[i]), xytext=(3, 3), textcoords="offset points", fontsize=6.5
            )
        ax.set_xlim(-0.5, khat.size - 0.5)
    ax.set_ylim(min(-0.1, float(np.nanmin(khat)) - 0.1), max(1.1, float(np.nanmax(khat)) + 0.1))
    ax.set_ylabel("Pareto shape k (PSIS-LOO, dimensionless)")
    # Outside the axes: a legend inside could hide the very point that matters.
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7.5)
    return fig
