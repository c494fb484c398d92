"""Campaign figures: each parameter across members, and the prior sensitivity."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from bayes_tactile.reporting.plots.style import (
    PALETTE,
    ROLE_COLORS,
    figure_legend,
    figure_of,
    new_figure,
    panel_grid,
    parameter_label,
    parameter_scale,
    parameter_symbol,
    styled,
    tint,
)

_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "<")


@styled
def forest_plot(
    labels: Sequence[str],
    intervals: Mapping[str, np.ndarray],
    *,
    groups: Sequence[str] | None = None,
    ncols: int = 3,
    fig: Figure | None = None,
) -> Figure:
    """One panel per parameter: median and 90% interval of every member (rows ``labels``).

    ``intervals``: per parameter an (m, 3) array of q05, q50, q95 (SI; NaN where a
    member lacks it); ``groups``: a label per member that sets colour and marker.
    """
    labels = list(labels)
    m = len(labels)
    names = list(intervals)
    if not names or not m:
        raise ValueError("forest_plot needs at least one parameter and one member")
    for name, values in intervals.items():
        if np.shape(values) != (m, 3):
            raise ValueError(f"intervals[{name!r}] has shape {np.shape(values)}; expected ({m}, 3)")
    groups = list(groups) if groups is not None else [""] * m
    if len(groups) != m:
        raise ValueError(f"{len(groups)} groups for {m} members")
    styles = {
        g: (PALETTE[i % len(PALETTE)], _MARKERS[i % len(_MARKERS)])
        for i, g in enumerate(dict.fromkeys(groups))
    }
    size = (3.2, max(2.2, 0.28 * m + 1.2))
    fig, axes = panel_grid(len(names), ncols, size, fig, pad=(1.8, 0.0), sharey=True)
    y = np.arange(m)[::-1]
    for ax, name in zip(axes, names, strict=True):
        values = np.asarray(intervals[name], dtype=float) * parameter_scale(name)
        for i in range(m):
            color, marker = styles[groups[i]]
            if not np.all(np.isfinite(values[i])):
                continue
            ax.plot(values[i, [0, 2]], [y[i], y[i]], color=color, lw=1.6)
            ax.plot(
                values[i, 1],
                y[i],
                marker=marker,
                color=color,
                ls="none",
                ms=5.5,
                label=groups[i] or None,
            )
        ax.set_xlabel(parameter_label(name))
        ax.set_yticks(y, labels)
        ax.tick_params(axis="y", labelsize=7.5, labelleft=ax.get_subplotspec().is_first_col())
    if any(groups):
        figure_legend(fig, axes, ncols=len(styles))
    return fig


@styled
def sensitivity_plot(
    parameters: Sequence[str],
    priors: Sequence[str],
    shifts: np.ndarray,
    *,
    ax: Axes | None = None,
) -> Figure:
    """Shift of each posterior median between priors, in posterior sd (a dot per prior).

    ``shifts``: (parameters, priors) array of ``(median - median_ref) / sd_ref``.
    """
    shifts = np.asarray(shifts, dtype=float)
    p, r = len(parameters), len(priors)
    if shifts.shape != (p, r):
        raise ValueError(f"shifts has shape {shifts.shape}; expected ({p}, {r})")
    if ax is None:
        fig, ax = new_figure((6.0, 0.35 * p + 1.6))
    else:
        fig = figure_of(ax)
    y = np.arange(p)[::-1]
    ax.axvspan(-1.0, 1.0, color=tint(ROLE_COLORS["posterior"], 0.15), label="|shift| < 1 sd")
    ax.axvline(0.0, color=ROLE_COLORS["reference"], lw=1.0)
    offsets = np.linspace(-0.15, 0.15, r) if r > 1 else np.zeros(1)
    for j, prior in enumerate(priors):
        ax.plot(
            shifts[:, j],
            y + offsets[j],
            ls="none",
            marker=_MARKERS[j % len(_MARKERS)],
            color=PALETTE[(j + 1) % len(PALETTE)],
            label=prior,
        )
    ax.set_yticks(y, [parameter_symbol(name) for name in parameters])
    finite = shifts[np.isfinite(shifts)]
    if finite.size and np.max(np.abs(finite)) > 20:
        ax.set_xscale("symlog", linthresh=1.0)
    ax.set_xlabel("shift of the posterior median (reference posterior sd)")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7.5)
    return fig
