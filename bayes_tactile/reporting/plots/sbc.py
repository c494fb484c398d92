"""Simulation-based calibration figures: rank histograms and ECDF differences."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from matplotlib.figure import Figure
from scipy import stats

from bayes_tactile.reporting.plots.style import (
    ROLE_COLORS,
    panel_grid,
    parameter_symbol,
    styled,
    tint,
)


@styled
def rank_histograms(
    ranks: Mapping[str, np.ndarray],
    L: int,
    bins: int,
    *,
    level: float = 0.99,
    ncols: int = 4,
    fig: Figure | None = None,
) -> Figure:
    """One histogram of the SBC ranks (``0..L``) per parameter, with the binomial band.

    ``bins`` divides ``L + 1``; ``level``: coverage of the band of each bin count,
    Binomial(N, 1/bins) (Talts et al. 2018).
    """
    if (L + 1) % bins:
        raise ValueError(f"bins = {bins} does not divide L + 1 = {L + 1}")
    names = list(ranks)
    fig, axes = panel_grid(len(names), ncols, (2.7, 2.3), fig)
    width = (L + 1) // bins
    for ax, name in zip(axes, names, strict=True):
        r = np.asarray(ranks[name], dtype=int)
        n = r.size
        lo, hi = stats.binom.ppf([(1 - level) / 2, (1 + level) / 2], n, 1.0 / bins)
        ax.axhspan(
            lo,
            hi,
            color=tint(ROLE_COLORS["reference"], 0.25),
            lw=0,
            label=f"{level:.0%} band of a bin count",
        )
        ax.axhline(n / bins, color=ROLE_COLORS["reference"], lw=1.0, ls="--")
        counts = np.bincount(r // width, minlength=bins)
        ax.bar(
            np.arange(bins) * width,
            counts,
            width=width,
            align="edge",
            color=tint(ROLE_COLORS["posterior"], 0.7),
            edgecolor=ROLE_COLORS["posterior"],
            lw=0.8,
        )
        ax.set_xlim(0, L + 1)
        ax.set_title(parameter_symbol(name))
        ax.set_xlabel(f"rank of the truth among {L} draws")
        ax.set_ylabel("replicates")
    return fig


@styled
def ecdf_difference_plot(
    ranks: Mapping[str, np.ndarray],
    L: int,
    band: Mapping[str, object],
    *,
    ncols: int = 4,
    fig: Figure | None = None,
) -> Figure:
    """ECDF of the fractional ranks minus the uniform CDF, with a simultaneous band.

    ``band``: ``z``, ``lower``, ``upper`` as from
    :func:`bayes_tactile.workflows.sbc.uniformity.uniformity_report`.
    """
    names = list(ranks)
    fig, axes = panel_grid(len(names), ncols, (2.7, 2.3), fig)
    z = np.asarray(band["z"], dtype=float)
    for ax, name in zip(axes, names, strict=True):
        r = np.asarray(ranks[name], dtype=int)
        n = r.size
        # The ECDF is 0 below the first point and 1 at z = 1: both ends sit on zero.
        zz = np.concatenate([[0.0], z, [1.0]])
        lower = np.concatenate([[0.0], np.asarray(band["lower"], dtype=float) / n - z, [0.0]])
        upper = np.concatenate([[0.0], np.asarray(band["upper"], dtype=float) / n - z, [0.0]])
        ax.fill_between(
            zz, lower, upper, step="post", color=tint(ROLE_COLORS["reference"], 0.25), lw=0
        )
        below = np.cumsum(np.bincount(r, minlength=L + 1))[:-1]
        difference = np.concatenate([[0.0], below / n - z, [0.0]])
        ax.step(zz, difference, where="post", color=ROLE_COLORS["posterior"], lw=1.3)
        ax.axhline(0.0, color=ROLE_COLORS["reference"], lw=0.8, ls="--")
        ax.set_xlim(0, 1)
        ax.set_title(parameter_symbol(name))
        ax.set_xlabel("fractional rank")
        ax.set_ylabel("ECDF - uniform CDF")
    return fig
