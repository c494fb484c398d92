"""Figures of the parameter posterior: prior-versus-posterior marginals and a corner plot.

Parameters are given in SI units and shown in display units (kPa, fF).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from bayes_tactile.reporting.plots.style import (
    ROLE_COLORS,
    figure_legend,
    panel_grid,
    parameter_label,
    parameter_scale,
    styled,
)

#: Contour levels of :func:`corner_plot`: the mass inside 1 and 2 "sigma" of a 2-D
#: normal, 1 - exp(-1/2) = 39.3% and 1 - exp(-2) = 86.5% (not 68% and 95%, which are
#: the 1-D intervals and would mislead on a 2-D plot).
CORNER_LEVELS = (1.0 - math.exp(-0.5), 1.0 - math.exp(-2.0))

#: Caption to print with a corner plot.
CORNER_CAPTION = (
    "Posterior corner plot. Diagonal: marginal histograms (dashed lines: 5%, 50% and 95% "
    "quantiles). Off-diagonal: contours enclosing 39% and 86% of the posterior mass, "
    "that is 1 and 2 sigma of a two-dimensional normal (not 68% and 95%)."
)

Prior = np.ndarray | Callable[[np.ndarray], np.ndarray]


@styled
def prior_posterior_marginals(
    posterior: Mapping[str, Any],
    prior: Mapping[str, Prior] | None = None,
    names: Sequence[str] | None = None,
    *,
    bins: int = 40,
    ncols: int = 3,
    reference: Mapping[str, float] | None = None,
    reference_label: str = "reference",
    fig: Figure | None = None,
) -> Figure:
    """Marginal posterior of each parameter (filled histogram) against its prior (a line).

    ``prior``: per parameter, prior draws or a density ``pdf(x_SI) -> 1/SI``;
    ``reference``: values to mark (SI). An axis is cut at six posterior widths.
    """
    names = list(names) if names is not None else list(posterior)
    if not names:
        raise ValueError("no parameters to show")
    prior = prior or {}
    fig, axes = panel_grid(len(names), ncols, (2.6, 2.2), fig, pad=(0.4, 0.5))
    for ax, name in zip(axes, names, strict=True):
        scale = parameter_scale(name)
        post = np.asarray(posterior[name], dtype=float).ravel() * scale
        lo, hi = np.quantile(post, [0.005, 0.995])
        width = max(hi - lo, 1e-12 * max(abs(hi), 1.0))
        x_lo, x_hi = lo - 0.5 * width, hi + 0.5 * width
        spec = prior.get(name)
        prior_draws = None
        if spec is not None and not callable(spec):
            prior_draws = np.asarray(spec, dtype=float).ravel() * scale
            p_lo, p_hi = np.quantile(prior_draws, [0.005, 0.995])
            x_lo, x_hi = min(x_lo, p_lo), max(x_hi, p_hi)
        centre = 0.5 * (lo + hi)
        cut = x_lo < centre - 6 * width or x_hi > centre + 6 * width
        x_lo, x_hi = max(x_lo, centre - 6 * width), min(x_hi, centre + 6 * width)
        # Posterior bins on its own range, so a wide prior does not coarsen it.
        post_edges = np.linspace(lo - 0.1 * width, hi + 0.1 * width, bins + 1)
        edges = np.linspace(x_lo, x_hi, bins + 1)
        ax.hist(
            post,
            bins=post_edges,
            density=True,
            histtype="stepfilled",  # one polygon per panel, not a patch per bin
            color=ROLE_COLORS["posterior"],
            alpha=0.45,
            label="posterior",
        )
        if prior_draws is not None:
            # Density over all prior draws, so a cut axis does not inflate it.
            counts, _ = np.histogram(prior_draws, bins=edges)
            density = counts / (prior_draws.size * np.diff(edges))
            ax.stairs(density, edges, color=ROLE_COLORS["prior"], lw=1.6, label="prior")
        elif callable(spec):
            x = np.linspace(x_lo, x_hi, 300)
            ax.plot(
                x,
                np.asarray(spec(x / scale), dtype=float) / scale,
                color=ROLE_COLORS["prior"],
                lw=1.6,
                label="prior",
            )
        if reference is not None and name in reference:
            ax.axvline(
                reference[name] * scale,
                color=ROLE_COLORS["paper"],
                ls="-.",
                lw=1.3,
                label=reference_label,
            )
        if cut:
            ax.text(
                0.98,
                0.95,
                "prior extends\nbeyond axis",
                transform=ax.transAxes,
                ha="right",
                va="top",
                fontsize=7,
                color=ROLE_COLORS["prior"],
            )
        ax.set_xlim(x_lo, x_hi)
        ax.set_xlabel(parameter_label(name))
        ax.set_yticks([])
        ax.grid(False, axis="y")
    axes[0].set_ylabel("density")
    figure_legend(fig, axes)
    return fig


@styled
def corner_plot(
    draws: Mapping[str, Any],
    names: Sequence[str] | None = None,
    *,
    truths: Mapping[str, float] | None = None,
    bins: int = 30,
    span: float = 0.995,
    fig: Figure | None = None,
) -> Figure:
    """Corner plot (``corner.corner``) with 39% and 86% contours (:data:`CORNER_LEVELS`).

    Parameters without spread are left out; ``span``: the central fraction of the
    draws each axis spans; ``truths``: values to mark (SI).
    """
    import corner  # imported here: it pulls in pyplot, which the rest of the package avoids

    if not 0.0 < span <= 1.0:
        raise ValueError(f"span = {span!r}: must lie in (0, 1]")
    names = list(names) if names is not None else list(draws)
    columns = [np.asarray(draws[n], dtype=float).ravel() * parameter_scale(n) for n in names]
    keep = [i for i, c in enumerate(columns) if np.ptp(c) > 0]
    if len(keep) < 2:
        raise ValueError(f"a corner plot needs two parameters with spread; got {names}")
    names = [names[i] for i in keep]
    data = np.column_stack([columns[i] for i in keep])
    k = len(names)
    if fig is None:
        # corner sets its own spacing with subplots_adjust: no layout engine here.
        fig = Figure(figsize=(1.9 * k + 0.8, 1.9 * k + 0.8))
    truth_values = None
    if truths is not None:
        truth_values = [truths[n] * parameter_scale(n) if n in truths else None for n in names]
    corner.corner(
        data,
        fig=fig,
        labels=[parameter_label(n) for n in names],
        levels=CORNER_LEVELS,
        bins=bins,
        range=[span] * k if span < 1.0 else None,
        quantiles=(0.05, 0.5, 0.95),
        smooth=1.0,
        plot_datapoints=False,
        fill_contours=True,
        color=ROLE_COLORS["posterior"],
        truths=truth_values,
        truth_color=ROLE_COLORS["paper"],
        label_kwargs={"fontsize": 9},
        max_n_ticks=4,
    )
    for ax in fig.axes:
        ax.tick_params(labelsize=7.5)
        ax.grid(False)
    fig.suptitle(
        "posterior; contours enclose 39% and 86% of the mass (1\u03c3 and 2\u03c3 of a 2-D normal)",
        fontsize=10,
    )
    return fig
